# @package _global_
# The shift benchmark on the MAV demo (EuRoC layout of scripts/make_demo_data.py), end to end: three
# members of experiment=mav_demo (seeds 0, 1, 2) trained on the first 400 frames of outdoor_01 as a
# multirun; when the sweep ends, the shift_study callback (rotlearn/shift_study.py) evaluates seed 0 with
# every OOD method (ood=all, with the rule `any` of dt, sharpness and the ensemble as on the KITTI demo) on the rest of outdoor_01 (test_outdoor, 199 pairs, the second half
# corrupted), once per image corruption x severity 1, 3, 5 and once with all eight types together, and
# writes <sweep>/shift/shift.md and shift.csv. The scene shift of the MAV study (indoor, transition) is
# experiment=mav_demo's own splits; here the test frames come from the training flight.
#   python scripts/make_demo_data.py --out demo_data
#   python train.py experiment=shift_mav_demo
# The members' recipe is experiment=mav_demo's (the same network, input scaling, rate and epochs); only
# the splits differ.
defaults:
  - override /data: mav
  - override /ood: dt
  - override /logger: csv

task_name: shift_mav_demo
model:
  channels: [16, 32, 64, 128, 128, 128, 128]
  hidden: 128
  norm: none
data:
  root: demo_data/euroc
  image_size: 64
  batch_size: 16
  reverse_pairs: true
  splits:
    train:
      - {seq: outdoor_01, frames: [0, 400]}
    test_outdoor:
      - {seq: outdoor_01, frames: [400, null]}
  test_splits: [test_outdoor]
  val_split: test_outdoor
optim:
  lr: 1.0e-3
trainer:
  max_epochs: 15
  enable_progress_bar: false

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      seed: 0,1,2
  callbacks:
    shift_study:
      _target_: rotlearn.shift_study.ShiftStudy
      corruptions: [erase, noise, blur, brightness, contrast, jpeg, occlusion, swap,
                    [erase, noise, blur, brightness, contrast, jpeg, occlusion, swap]]
      severities: [1, 3, 5]
      corrupt_fraction: 0.5
      ood: all
      overrides: ["ood.ae.epochs=3", "ood.ae.share_dir={sweep_dir}/autoencoders", "ood.any.methods=[dt,sharpness,ensemble]",
                  "ood.any.q=[0.95,0.9]"]
