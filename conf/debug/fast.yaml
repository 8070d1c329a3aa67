# @package _global_
# One batch of train/val/test, no logger: checks that a config runs end to end.
defaults:
  - override /logger: none
trainer:
  fast_dev_run: true
  enable_progress_bar: false
