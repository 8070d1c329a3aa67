# @package _global_
# Fig. 5 of the paper (ShapeNet airplanes, section VI-B; svd9 added): 10 trials per representation, learning
# rate log-uniform in [1e-4, 1e-3] (drawn per seed, so each seed gives the four representations the
# same rate), 150 epochs of 200 iterations (one random cloud x 10 rotations Exp(a), a ~ N(0, I));
# test: 100 rotations of each of the 400 held-out clouds.
# `python train.py experiment=shapenet_fig5 data.root=/path/to/shapenet_airplane`
defaults:
  - override /data: shapenet
  - override /model: pointnet
  - override /logger: csv

task_name: shapenet_fig5
optim:
  lr_range: [1.0e-4, 1.0e-3]
data:
  n_points: null            # the first half of each cloud's points, as the authors
  rotations_per_batch: 10
  batches_per_epoch: 200
  test_rotations: 100
  val_source: test          # every training cloud trained on, as the authors; validation = a test-cloud curve
trainer:
  max_epochs: 150
  enable_progress_bar: false

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      rep: quat,6D,A,svd9
      seed: range(10)
