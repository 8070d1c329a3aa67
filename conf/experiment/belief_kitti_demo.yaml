# @package _global_
# The belief study (issue 13) on the KITTI demo: experiment=kitti_demo's network, data and training (10
# epochs) with the A setting chosen on validation in that study (docs/results.md, "The KITTI demo: the
# study"): A's linear parameters trained by the Haar-normalised NLL alone at Adam lr 2e-3 (val
# log-likelihood 19.20, against 17.81 for experiment=belief_synthetic's recipe, log concentration + 30 x
# chordal at 1e-3, and 17.51 / 17.40 for this setting at 1e-3 / 4e-3). Validation on sequence 10, held out
# from training (data.val_seq), so that the temperature is fitted without the test pairs; test on sequence
# 00 with its second half erased (severity 3) for DT's AUROC.
#   python scripts/make_demo_data.py --out demo_data
#   python train.py experiment=belief_kitti_demo
# The study's other rows (docs/results.md, "Beliefs"):
#   A + chordal:        loss=chordal '~loss.chordal_weight' optim.lr=1e-3
#   synthetic recipe:   rep.concentration=log loss.chordal_weight=30 optim.lr=1e-3
#   fisher + nll:       rep=fisher        (its own choice on validation among 5e-4, 1e-3, 2e-3, 4e-3 is also 2e-3)
#   6D, svd9:           rep=6D '~rep.concentration' loss=chordal '~loss.chordal_weight' optim.lr=1e-3 calibrate=none
defaults:
  - kitti_demo
  - override /rep: A
  - override /loss: nll
  - override /ood: dt

task_name: belief_kitti_demo
rep:
  concentration: linear
loss:
  chordal_weight: 0.0
optim:
  lr: 2.0e-3
calibrate: temperature
data:
  val_seq: "10"
  corrupt_fraction: 0.5
