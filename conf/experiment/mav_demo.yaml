# @package _global_
# A quick CPU run of the Fig. 8 protocol on the demo data of scripts/make_demo_data.py (EuRoC layout):
# train on the first 500 frames of outdoor_01; test on the rest of outdoor_01, + indoor_01,
# + transition_01. 64 x 64 crops, the narrow CNN of experiment=kitti_demo. ood=dt (dispersion
# thresholding) so that metrics.json reports every named test split.
#   python scripts/make_demo_data.py --out demo_data
#   python train.py experiment=mav_demo              (data.root=... for another folder)
defaults:
  - override /data: mav
  - override /ood: dt
  - override /logger: csv

task_name: mav_demo
model:
  channels: [16, 32, 64, 128, 128, 128, 128]
  hidden: 128
  norm: none      # the paper's units (data=mav's default is norm=batch)
data:
  root: demo_data/euroc
  image_size: 64
  batch_size: 16
  reverse_pairs: true
  splits:
    train:
      - {seq: outdoor_01, frames: [0, 500]}
    test_outdoor:
      - {seq: outdoor_01, frames: [500, null]}
    test_outdoor_indoor:
      - {seq: outdoor_01, frames: [500, null]}
      - {seq: indoor_01}
    test_outdoor_indoor_transition:
      - {seq: outdoor_01, frames: [500, null]}
      - {seq: indoor_01}
      - {seq: transition_01}
  train_split: train
  test_splits: [test_outdoor, test_outdoor_indoor, test_outdoor_indoor_transition]
  val_split: test_outdoor
optim:
  lr: 1.0e-3
trainer:
  max_epochs: 15
  enable_progress_bar: false
