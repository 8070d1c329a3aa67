# Deep ensemble: the score is the spread of the members' rotations (mean angle, degrees, to their
# chordal mean). The evaluated model is always a member; the others: ood.members=[a.ckpt,b.ckpt] and/or
# ood.sweep_dir=<multirun dir> (checkpoints/last.ckpt of each finished run but the evaluated one).
# Members must share the evaluated model's rep and data config (all data.* but seed). Any representation.
#   python eval.py ckpt_path=<sweep>/0_A_seed0/checkpoints/last.ckpt ood=ensemble ood.sweep_dir=<sweep>
# Options and defaults: rotlearn/config_schema.py EnsembleOptions.
defaults:
  - /schema/ood/ensemble@_here_
  - _self_
