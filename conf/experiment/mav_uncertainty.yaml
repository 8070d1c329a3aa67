# @package _global_
# experiment=kitti_uncertainty's recipe on MAV flights (EuRoC layout), not re-chosen: A's 10 linear
# parameters trained by the Haar-normalised NLL alone (Adam lr 2e-3), experiment=mav_demo's narrow CNN,
# 64 px crops and 15 epochs; the score any(dt, swap) at q = 0.85 beside every alternative; thresholds and the
# temperature fitted on a validation flight of another scene (data.ood_fit_split=val). Whole flights as
# splits: train on outdoor_01, validate on indoor_01, test on transition_01 with its second half erased.
# On generated drone flights of three scenes (docs/results.md, "Uncertainty on scenes nobody tuned for"):
#   python scripts/make_demo_data.py --out demo_pano/motorcycle --panorama mosaic --mav-trajectory drone \
#     --panorama-vfov 16 --exposure-drift 0.2 --motion-blur 0.5 --mav-frames 3000 --frames 12 \
#     --val-panorama <skimage>/data/cell.png --mav-val-seqs indoor_01 \
#     --test-panorama <skimage>/data/motorcycle_left.png --mav-test-seqs transition_01
#   python train.py experiment=mav_uncertainty        (data.root=... and data.splits for your own flights)
defaults:
  - override /data: mav
  - override /rep: A
  - override /loss: nll
  - override /ood: all
  - override /logger: csv

task_name: mav_uncertainty
model:            # experiment=mav_demo's
  channels: [16, 32, 64, 128, 128, 128, 128]
  hidden: 128
  norm: none
trainer:
  max_epochs: 15
  enable_progress_bar: false
rep:
  concentration: linear
loss:
  chordal_weight: 0.0
optim:
  lr: 2.0e-3
calibrate: temperature
data:
  root: demo_pano/motorcycle/euroc
  image_size: 64
  batch_size: 16
  reverse_pairs: true
  splits:
    train:
      - {seq: outdoor_01}
    val:
      - {seq: indoor_01}
    test:
      - {seq: transition_01}
  train_split: train
  test_splits: [test]
  val_split: val
  ood_fit_split: val
  corrupt_fraction: 0.5
ood:
  methods: [any, dt, entropy, dt_band, sharpness, swap]
  any:
    methods: [dt, swap]
    q: 0.85
