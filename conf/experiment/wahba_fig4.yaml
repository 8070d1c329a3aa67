# @package _global_
# Fig. 4 of the paper: test error against the maximum rotation angle phi_max in {10, 100, 180} deg,
# 100 epochs at lr 5e-4 (as the authors' code). `python train.py experiment=wahba_fig4`, then
# `python scripts/results.py <sweep dir> --fig4`.
defaults:
  - override /data: synthetic
  - override /logger: csv

task_name: wahba_fig4
optim:
  lr: 5.0e-4
trainer:
  max_epochs: 100
  enable_progress_bar: false

hydra:
  mode: MULTIRUN
  sweep:
    subdir: ${hydra.job.num}_${rep.name}_phi${data.phi_max}_seed${seed}
  sweeper:
    params:
      rep: quat,6D,A
      data.phi_max: 10,100,180
      seed: 0
