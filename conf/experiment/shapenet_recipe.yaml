# @package _global_
# The paper's ShapeNet-airplane protocol (experiment=shapenet_fig5: one random cloud x 10 rotations per
# iteration, 200 iterations per epoch, the first half of each cloud's points, 150 epochs, the test on 100
# rotations of each of the 400 held-out clouds) trained with rotlearn's recipe: a one-cycle learning-rate
# schedule peaking at 1e-2 and gradient clipping at norm 1. Chosen on a validation split held out from the
# training clouds (data.val_source=train) among 6 recipes at 10 epochs, rep=A, seed 0 (docs/results.md,
# "ShapeNet airplanes"); one run per call, any representation:
#   python train.py experiment=shapenet_recipe data.root=/path/to/shapenet_airplane rep=A seed=1
defaults:
  - override /data: shapenet
  - override /model: pointnet
  - override /scheduler: onecycle
  - override /logger: csv

task_name: shapenet_recipe
optim:
  lr: 1.0e-2
data:
  n_points: null
  rotations_per_batch: 10
  batches_per_epoch: 200
  test_rotations: 100
  val_source: test          # as shapenet_fig5: every training cloud trained on (the comparison is on the test set)
trainer:
  max_epochs: 150
  gradient_clip_val: 1.0
  enable_progress_bar: false
