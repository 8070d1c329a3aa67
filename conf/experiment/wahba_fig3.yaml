# @package _global_
# Fig. 3 of the paper: 25 trials per representation, learning rate log-uniform in [1e-4, 1e-3]
# (drawn per seed, so each seed gives the three representations the same rate), phi_max 180 deg,
# 250 epochs. `python train.py experiment=wahba_fig3`, then
# `python scripts/results.py <sweep dir> --fig3`.
defaults:
  - override /data: synthetic
  - override /logger: csv

task_name: wahba_fig3
optim:
  lr_range: [1.0e-4, 1.0e-3]
data:
  phi_max: 180.0
  sigma: 0.01
trainer:
  max_epochs: 250
  enable_progress_bar: false

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      rep: quat,6D,A
      seed: range(25)
