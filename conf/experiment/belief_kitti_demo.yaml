# @package _global_
# The belief study (issue 13) on the KITTI demo: experiment=kitti_demo's network, data and training (10
# epochs, lr 1e-3) with the belief recipe of experiment=belief_synthetic (A with a log-scale concentration
# output, the Haar-normalised NLL plus 30 x the chordal loss). Validation on sequence 10, held out from
# training (data.val_seq), so that the temperature is fitted without the test pairs; test on sequence 00
# with its second half erased (severity 3) for DT's AUROC.
#   python scripts/make_demo_data.py --out demo_data
#   python train.py experiment=belief_kitti_demo
# The study's other rows (docs/results.md, "Beliefs"), as in belief_synthetic:
#   A + chordal:   rep.concentration=linear loss=chordal '~loss.chordal_weight'
#   fisher + nll:  rep=fisher rep.concentration=linear loss.chordal_weight=0
#   6D, svd9:      rep=6D '~rep.concentration' loss=chordal '~loss.chordal_weight' calibrate=none
defaults:
  - kitti_demo
  - override /rep: A
  - override /loss: nll
  - override /ood: dt

task_name: belief_kitti_demo
rep:
  concentration: log
loss:
  chordal_weight: 30.0
calibrate: temperature
data:
  val_seq: "10"
  corrupt_fraction: 0.5
