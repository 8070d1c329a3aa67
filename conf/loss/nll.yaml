# Negative log-likelihood of the target under the belief of the representation (rep=A or fisher),
# Haar-normalised; mix in the chordal point loss with chordal_weight > 0. Options and defaults:
# rotlearn/config_schema.py NLLLossConfig.
defaults:
  - /schema/loss/nll@_here_
  - _self_
