# @package _global_
# Fig. 8 (experiment=mav_fig8) at demo scale: the data, network and settings of experiment=mav_demo
# (64 x 64 crops of the demo flights, the narrow CNN, 15 epochs), rep 6D and A with ood=all: 6D,
# 6D + AE (q 1.0), A, A + DT (q 0.5, the paper's for this figure). The autoencoder trains once,
# for 5 epochs, and serves both representations.
#   python scripts/make_demo_data.py --out demo_data
#   python train.py experiment=mav_fig8_demo
#   python scripts/ood_tables.py <sweep dir> --splits
defaults:
  - mav_demo
  - override /ood: all

task_name: mav_fig8_demo
ood:
  dt: {q: 0.5}
  entropy: {q: 0.5}
  ae:
    epochs: 5
    share_dir: ${hydra:sweep.dir}/autoencoders

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      rep: 6D,A
