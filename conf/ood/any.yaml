# The combination rule: reject a sample when any of ood.methods rejects it at its own threshold (the
# ood.q-quantile of that method's scores on the training set), e.g. DT or the ensemble:
#   python eval.py ckpt_path=<run>/checkpoints/last.ckpt ood=any 'ood.methods=[dt,ensemble]' ood.ensemble.sweep_dir=<sweep>
# ood.<method> holds each member's options (ood.ensemble.members, ood.ae.epochs, ...); their q is not used:
# ood.q applies to every member. Every member must apply (ood=dt needs rep=A or fisher, ...), else it fails
# before the evaluation. Score: the largest of the members' quantile levels (rotlearn/ood/methods.py AnyRule).
# Options and defaults: rotlearn/config_schema.py AnyOptions, AnyConfig.
defaults:
  - /schema/ood/any@_here_
  - /schema/autoencoder@_global_.autoencoder
  - _self_

mcdropout:
  seed: ${seed}
