# @package _global_
# Table I (experiment=kitti_table1) at demo scale: the data, network and settings of
# experiment=kitti_demo, test sequence 00 (add data.test_seq='"02"' etc. or sweep it), quat / 6D / A,
# ood=all (A + DT, 6D + AE), the second half of the test set corrupted. The autoencoder trains for
# 3 epochs here (ood.ae.epochs), once for the three representations (ood.ae.share_dir).
#   python scripts/make_demo_data.py --out demo_data
#   python train.py experiment=kitti_table1_demo
#   python scripts/ood_tables.py <sweep dir>
defaults:
  - kitti_demo
  - override /ood: all

task_name: kitti_table1_demo
data:
  corrupt_fraction: 0.5
ood:
  ae:
    epochs: 3
    share_dir: ${hydra:sweep.dir}/autoencoders   # trained once, shared by quat, 6D and A

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      rep: quat,6D,A
