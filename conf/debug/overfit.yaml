# @package _global_
# Overfit a single training batch.
trainer:
  overfit_batches: 1
  max_epochs: 50
