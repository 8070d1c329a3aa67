# @package _global_
# Fig. 8 of the paper (MAV, section VI): train on outdoor frames; test on outdoor,
# outdoor+indoor and outdoor+indoor+transition frames. 25 epochs, lr 1e-4, two grey frames, resize
# 256, centre crop 224, (x - 0.45) / 0.25.
# The splits below name the sequences that scripts/make_demo_data.py writes (outdoor_01, indoor_01,
# transition_01); for your own flights override data.splits with your sequence names and frame
# ranges ([start, end), indices into cam0/data.csv; whole sequence: {seq: NAME}).
# A multirun over rep=6D,A with ood=all: the figure's 6D, 6D + AE (q 1.0), A and A + DT (q 0.5, as
# in Fig. 8); one autoencoder, trained on the outdoor frames, serves both representations.
# `python train.py experiment=mav_fig8 data.root=demo_data/euroc`, then
# `python scripts/ood_tables.py <sweep dir> --splits` (the table and fig8.png).
defaults:
  - override /data: mav
  - override /model: cnn
  - override /ood: all
  - override /logger: csv

task_name: mav_fig8
# The paper's network and inputs, pinned (data=mav's defaults are rotlearn's recipe, docs/recipes.md).
model:
  norm: none
optim:
  lr: 1.0e-4
ood:
  dt: {q: 0.5}
  entropy: {q: 0.5}
  ae:
    share_dir: ${hydra:sweep.dir}/autoencoders
data:
  mean: 0.45
  std: 0.25
  splits:
    train:
      - {seq: outdoor_01, frames: [0, 150]}
    test_outdoor:
      - {seq: outdoor_01, frames: [150, null]}
    test_outdoor_indoor:
      - {seq: outdoor_01, frames: [150, null]}
      - {seq: indoor_01}
    test_outdoor_indoor_transition:
      - {seq: outdoor_01, frames: [150, null]}
      - {seq: indoor_01}
      - {seq: transition_01}
  train_split: train
  test_splits: [test_outdoor, test_outdoor_indoor, test_outdoor_indoor_transition]
  val_split: test_outdoor
trainer:
  max_epochs: 25
  enable_progress_bar: false

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      rep: 6D,A
