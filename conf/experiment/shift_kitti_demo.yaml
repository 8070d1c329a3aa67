# @package _global_
# The shift benchmark on the KITTI demo (docs/uncertainty.md, "Which score to trust"), end to end: three
# members of experiment=kitti_demo (seeds 0, 1, 2) trained as a multirun; when the sweep ends, the
# shift_study callback (rotlearn/shift_study.py) evaluates seed 0 with every OOD method (ood=all: dt,
# dt_band, entropy, sharpness, ae, the ensemble of the three, and the rule `any` of dt, sharpness and the
# ensemble at q = 0.95, chosen on two validation sets: docs/results.md) on test sequence 00 with its second
# half corrupted, once per image corruption x severity 1, 3, 5 and once with all eight types together
# (27 eval.py runs in <sweep>/shift), and writes <sweep>/shift/shift.md and shift.csv (the tables of
# scripts/ood_tables.py --shift). The methods fit on 4,000 of the 22,386 training pairs, evenly spread
# (data.ood_fit_pairs): ~1.7 min per evaluation on 2 CPU cores instead of ~4.
#   python scripts/make_demo_data.py --out demo_data
#   python train.py experiment=shift_kitti_demo
# Other corruptions or severities: hydra.callbacks.shift_study.corruptions=[erase,noise]
# hydra.callbacks.shift_study.severities=[3]; more members: hydra.sweeper.params.seed=0,1,2,3,4.
defaults:
  - kitti_demo

task_name: shift_kitti_demo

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
                  "ood.any.q=[0.95,0.9]", "data.ood_fit_pairs=4000"]
