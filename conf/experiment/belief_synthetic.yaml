# @package _global_
# A trained to be accurate and calibrated (issue 13), on synthetic Wahba problems whose noise level varies
# per problem (sigma log-uniform in [0.002, 0.2]) so that a belief has something to express. The recipe:
# A with a log-scale output for its concentration (rep.concentration=log), the Haar-normalised NLL plus 30 x
# the chordal loss, a one-cycle schedule peaking at 3e-3 with gradient clipping at norm 1, 100 epochs; after
# training the belief's concentration scale is fitted on the validation split (calibrate=temperature) and
# both beliefs are reported, with every OOD method (ood=all) on a test set whose second half has noise 0.5.
# Chosen on the validation error and log-likelihood of seed 0 among 10 settings (docs/results.md,
# "Beliefs"). Three seeds:
#   python train.py experiment=belief_synthetic
#   python scripts/ood_tables.py outputs/belief_synthetic/multiruns/<time> --belief
# The study's other rows are overrides of it (~key drops an option the other choice does not have):
#   A + chordal:   rep.concentration=linear loss=chordal '~loss.chordal_weight' optim.lr=1e-2
#   fisher + nll:  rep=fisher rep.concentration=linear loss.chordal_weight=0 optim.lr=1e-2
#   6D, svd9:      rep=6D '~rep.concentration' loss=chordal '~loss.chordal_weight' optim.lr=1e-2 calibrate=none
defaults:
  - override /data: synthetic
  - override /rep: A
  - override /loss: nll
  - override /scheduler: onecycle
  - override /ood: all
  - override /logger: csv

task_name: belief_synthetic
rep:
  concentration: log
loss:
  chordal_weight: 30.0
optim:
  lr: 3.0e-3
calibrate: temperature
data:
  phi_max: 180.0
  sigma: [0.002, 0.2]
  corrupt_fraction: 0.5
  corrupt_sigma: 0.5
trainer:
  max_epochs: 100
  gradient_clip_val: 1.0
  enable_progress_bar: false

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      seed: 0,1,2
