# @package _global_
# Implicit-PDF (rep=ipdf) on experiment=belief_kitti_demo's data and protocol: kitti_demo's network, data and
# training (10 epochs), validation on the held-out sequence 10 (the temperature is fitted on it), test on
# sequence 00 with its second half erased (severity 3) for DT's AUROC; trained by the Haar-normalised NLL alone
# (a point term is refused for ipdf). Its own settings, as experiment=belief_synthetic_ipdf: 256 training
# queries, the level-3 evaluation grid (36,864 points). The lr, chosen on the validation log-likelihood of the
# last epoch between 2e-3 (A's and fisher's choice here) and 1e-3: 1e-3 (docs/results.md, "Implicit-PDF on
# the KITTI demo and ShapeNet airplanes"). At this grid ipdf's beliefs are far coarser than the demo's errors
# (a tenth of a degree for A): the evaluation grid caps its log-likelihood near log 36,864 = 10.5.
# Its evaluation scores 36,864 rotations per pair: fitting DT on all 19,188 training pairs takes hours on a
# CPU; data.ood_fit_pairs=2000 (2,000 of them, evenly spread) is what the study used:
#   python scripts/make_demo_data.py --out demo_data
#   python train.py experiment=belief_kitti_demo_ipdf
# It does not pull belief_kitti_demo: that file sets rep.concentration, which ipdf has no option for.
defaults:
  - kitti_demo
  - override /rep: ipdf
  - override /loss: nll
  - override /ood: dt

task_name: belief_kitti_demo_ipdf
rep:
  train_queries: 256
  eval_grid: 3
loss:
  chordal_weight: 0.0
optim:
  lr: 1.0e-3
calibrate: temperature
data:
  val_seq: "10"
  corrupt_fraction: 0.5
  ood_fit_pairs: 2000
