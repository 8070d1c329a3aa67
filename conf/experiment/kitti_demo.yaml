# @package _global_
# A quick CPU run on the demo data of scripts/make_demo_data.py (KITTI layout, real photographs seen
# by a camera that only rotates): 64 x 64 frames, test sequence 00 (1,599 pairs), trained on the other
# seven (22,386 pairs with the reversed ones) for 10 epochs, with a narrow version of the paper's CNN
# (same 7 + 2 layers; 1/4 of the widths in the first four conv layers and the hidden layer, 1/8 in the
# last three). Inputs normalised (x / 255 - 0.45) / 0.25 as the MAV ones, so that the corruption's
# erased rectangles (value 0) have the mean intensity (docs/datasets.md).
#   python scripts/make_demo_data.py --out demo_data
#   python train.py experiment=kitti_demo            (data.root=... for another folder)
defaults:
  - override /data: kitti
  - override /logger: csv

task_name: kitti_demo
model:
  channels: [16, 32, 64, 128, 128, 128, 128]
  hidden: 128
  norm: none      # the paper's units (data=kitti's default is norm=batch)
data:
  root: demo_data/kitti
  image_size: 64
  test_seq: "00"
  batch_size: 16
  mean: 0.45
  std: 0.25
optim:
  lr: 1.0e-3
trainer:
  max_epochs: 10
  enable_progress_bar: false
