# @package _global_
# A few epochs under Lightning's simple profiler (per-hook timings printed at the end).
trainer:
  max_epochs: 3
  profiler: simple
