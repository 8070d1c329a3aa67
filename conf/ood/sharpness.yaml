# Image sharpness band: keep pairs whose relative sharpness (the log variance of the Laplacian at full
# resolution minus that at half resolution, mean over the two frames: the finest detail against the next
# coarser scale) lies in the central band of the training pairs', between its (1-q)/2 and (1+q)/2
# quantiles. It reads the frames, not the network: too smooth (blur, jpeg) and too sharp (noise) frames are
# rejected, the image-quality shifts that DT does not see (docs/uncertainty.md). Image data only.
# Options and defaults: rotlearn/config_schema.py SharpnessOptions.
defaults:
  - /schema/ood/sharpness@_here_
  - _self_
