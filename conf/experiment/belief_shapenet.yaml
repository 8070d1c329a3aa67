# @package _global_
# The belief study (issue 13) on ShapeNet airplanes: the training protocol of experiment=shapenet_recipe
# (one random cloud x 10 rotations per iteration, 200 iterations per epoch, one-cycle schedule, gradient
# clipping at norm 1) with experiment=belief_synthetic's belief recipe (A with a log-scale concentration
# output, the Haar-normalised NLL plus 30 x the chordal loss, peak lr 3e-3, temperature calibration).
# Calibration needs a validation split that is not the test set: 50 training clouds x 10 rotations are held
# out from training (data.val_source=train), for every row. The test: the 400 held-out clouds x 100
# rotations, the second half of each cloud's rotations corrupted (points noise, severity 3) for DT's AUROC.
#   python train.py experiment=belief_shapenet data.root=/path/to/shapenet_airplane trainer.max_epochs=20
# The study's other rows (docs/results.md, "Beliefs"), as in belief_synthetic:
#   A + chordal:   rep.concentration=linear loss=chordal '~loss.chordal_weight' optim.lr=1e-2
#   fisher + nll:  rep=fisher rep.concentration=linear loss.chordal_weight=0 optim.lr=1e-2
#   6D, svd9:      rep=6D '~rep.concentration' loss=chordal '~loss.chordal_weight' optim.lr=1e-2 calibrate=none
defaults:
  - override /data: shapenet
  - override /model: pointnet
  - override /rep: A
  - override /loss: nll
  - override /scheduler: onecycle
  - override /ood: all
  - override /logger: csv

task_name: belief_shapenet
rep:
  concentration: log
loss:
  chordal_weight: 30.0
optim:
  lr: 3.0e-3
calibrate: temperature
data:
  n_points: null
  rotations_per_batch: 10
  batches_per_epoch: 200
  test_rotations: 100
  val_source: train
  corrupt_fraction: 0.5
trainer:
  max_epochs: 150
  gradient_clip_val: 1.0
  enable_progress_bar: false
