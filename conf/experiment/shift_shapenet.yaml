# @package _global_
# The shift benchmark on ShapeNet airplanes, end to end: three members of experiment=shapenet_recipe
# (seeds 0, 1, 2; validation on 50 training clouds held out, data.val_source=train) trained as a multirun;
# when the sweep ends, the shift_study callback (rotlearn/shift_study.py) evaluates seed 0 with every OOD
# method that applies to point clouds (ood=all: dt, dt_band, entropy for rep=A; the ensemble of the three;
# the rule `any` of dt and the ensemble) on the 400 held-out clouds with the second half of each cloud's
# rotations corrupted, once per point corruption x severity 1, 3, 5 and once with the four together (15
# eval.py runs in <sweep>/shift), and writes <sweep>/shift/shift.md, .csv.
#   python train.py experiment=shift_shapenet data.root=/path/to/shapenet_airplane
# The paper's budget is 150 epochs per member (trainer.max_epochs=20 for a CPU study).
defaults:
  - shapenet_recipe

task_name: shift_shapenet
data:
  val_source: train

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      seed: 0,1,2
  callbacks:
    shift_study:
      _target_: rotlearn.shift_study.ShiftStudy
      corruptions: [noise, outliers, dropout, partial, [noise, outliers, dropout, partial]]
      severities: [1, 3, 5]
      corrupt_fraction: 0.5
      ood: all
      overrides: ["ood.any.methods=[dt,ensemble]"]
