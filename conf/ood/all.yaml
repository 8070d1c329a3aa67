# Every method that applies to the checkpoint and data, compared on one risk-coverage plot: dt, dt_band and
# entropy for rep=A, ae, sharpness and swap for image pairs, mcdropout for a model with dropout, ensemble when
# ood.ensemble.members or ood.ensemble.sweep_dir is given, the combination rule any when ood.any.methods
# names its members (e.g. [dt,ensemble]; they take their options from ood.<method>). ood.<method> holds
# each method's options, with the defaults of ood=<method> (rotlearn/config_schema.py AllConfig: DtOptions,
# EntropyOptions, AeOptions, DtBandOptions, EnsembleOptions, McDropoutOptions, AnyOptions); ood.q: null
# uses each method's own ood.<method>.q; a value overrides them all.
# ood.methods=[dt,swap]: only these methods (each must apply), e.g. to leave out the autoencoder's training.
defaults:
  - /schema/ood/all@_here_
  - /schema/autoencoder@_global_.autoencoder
  - _self_

mcdropout:
  seed: ${seed}
