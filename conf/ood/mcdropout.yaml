# MC dropout: the score is the spread (as ood=ensemble's, degrees) of ood.passes forward passes with
# the network's dropout on, masks seeded per batch from ood.seed (the run's seed): deterministic.
# Needs a model trained with dropout: python train.py model.dropout=0.1 ...; any representation.
# Options and defaults: rotlearn/config_schema.py McDropoutOptions.
defaults:
  - /schema/ood/mcdropout@_here_
  - _self_

seed: ${seed}
