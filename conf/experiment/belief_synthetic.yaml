# @package _global_
# Beyond the paper (issue 7): A trained with the chordal point loss against the Bingham likelihood
# (loss=bingham), on synthetic Wahba problems whose noise level varies per problem (sigma
# log-uniform in [0.002, 0.2]) so that a belief has something to express. Evaluated after
# training (ood=all): point error, NLL of the targets, calibration (HDR reliability), and the OOD
# AUROC of tr(Lambda) (DT) and of the entropy on a test set whose second half has noise 0.5.
# `python train.py experiment=belief_synthetic`, then `python scripts/ood_tables.py <sweep dir> --belief`.
defaults:
  - override /data: synthetic
  - override /rep: A
  - override /ood: all
  - override /logger: csv

task_name: belief_synthetic
optim:
  lr: 5.0e-4
data:
  phi_max: 180.0
  sigma: [0.002, 0.2]
  corrupt_fraction: 0.5
  corrupt_sigma: 0.5
trainer:
  max_epochs: 100
  enable_progress_bar: false

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      loss: chordal,bingham
      seed: 0
