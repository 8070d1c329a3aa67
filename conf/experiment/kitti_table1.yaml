# @package _global_
# Table I of the paper (KITTI odometry, section VI-C): one model per test sequence 00, 02, 05
# and representation quat, 6D, A, trained on the other sequences of 00,02,05,06,07,08,09,10 (reversed
# pairs too), 50 epochs, lr 5e-4 (the authors used 1e-4 for sequence 05: add optim.lr=1e-4 and
# data.test_seq='"05"' for that run). ood=all scores every applicable method after training:
# A + DT (q 0.75) and 6D + AE (q 1.0, the autoencoder trained on the training frames), on the clean
# test set and on the one whose second half is corrupted (random erasing, data.corrupt_fraction).
# `python train.py experiment=kitti_table1 data.root=/data/kitti/dataset`, then
# `python scripts/ood_tables.py <sweep dir>` prints the table beside the paper's and plots Fig. 7.
defaults:
  - override /data: kitti
  - override /ood: all
  - override /logger: csv

task_name: kitti_table1
# The paper's network and inputs, pinned (data=kitti's defaults are rotlearn's recipe, docs/recipes.md).
model:
  norm: none
optim:
  lr: 5.0e-4
data:
  mean: 0.0       # x / 255
  std: 1.0
  corrupt_fraction: 0.5
  batch_size: 32
ood:
  ae:
    share_dir: ${hydra:sweep.dir}/autoencoders   # one autoencoder per test sequence, shared by quat, 6D, A
trainer:
  max_epochs: 50
  enable_progress_bar: false

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      data.test_seq: '"00","02","05"'
      rep: quat,6D,A
