# @package _global_
# Implicit-PDF (rep=ipdf) on experiment=belief_shapenet's data, protocol and evaluation (one random cloud x 10
# rotations per iteration, 200 iterations per epoch, one-cycle schedule, clipping at 1, 50 held-out training
# clouds x 10 rotations for validation and the temperature, the 400 test clouds x 100 rotations with the second
# half's points noised for DT), trained by the Haar-normalised NLL alone (a point term is refused for ipdf).
# Its own settings, as experiment=belief_synthetic_ipdf: 256 training queries, the level-3 evaluation grid
# (36,864 points), peak lr 1e-3 (ipdf's choice on synthetic validation; not compared on ShapeNet's). The grid
# bounds what ipdf can score: its density is at most 36,864 (log 10.5 nats) where the A family reaches 13
# here (docs/results.md, "The field's beliefs on the KITTI demo and ShapeNet airplanes").
# It does not pull belief_shapenet: that file sets rep.concentration, which ipdf has no option for.
#   python train.py experiment=belief_shapenet_ipdf data.root=/path/to/shapenet_airplane trainer.max_epochs=20
defaults:
  - override /data: shapenet
  - override /model: pointnet
  - override /rep: ipdf
  - override /loss: nll
  - override /scheduler: onecycle
  - override /ood: all
  - override /logger: csv

task_name: belief_shapenet_ipdf
rep:
  train_queries: 256
  eval_grid: 3
loss:
  chordal_weight: 0.0
optim:
  lr: 1.0e-3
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
