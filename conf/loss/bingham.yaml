# Negative log-likelihood of the target under the Bingham belief of A (rep=A): loss=nll's rep=A case,
# the same values (Haar-normalised); mix in the chordal point loss with chordal_weight > 0. Options
# and defaults: rotlearn/config_schema.py BinghamLossConfig.
defaults:
  - /schema/loss/bingham@_here_
  - _self_
