# Image sharpness band: keep pairs whose log variance of the Laplacian (the frames' fine texture, the
# usual blur / focus measure) lies in the central band of the training pairs', between its (1-q)/2 and
# (1+q)/2 quantiles. It reads the frames, not the network: the complement of DT on image-quality shifts
# (blur, jpeg, noise, contrast; docs/uncertainty.md). Image data only.
# Options and defaults: rotlearn/config_schema.py SharpnessOptions.
defaults:
  - /schema/ood/sharpness@_here_
  - _self_
