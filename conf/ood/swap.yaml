# Test-time augmentation for image pairs: the pair's two frames are swapped and the model is run again; the
# score is the angle (deg) between the first prediction R_21 and the inverse of the swapped one (R_12^T).
# A model that sees the pair's motion predicts inverse rotations, so the disagreement grows where it does not
# (one extra forward pass per pair). Keep pairs whose score is below the q-quantile of the training pairs'.
# Options and defaults: rotlearn/config_schema.py SwapOptions.
defaults:
  - /schema/ood/swap@_here_
  - _self_
