# torchvision ResNet-18/34/50 trunk (one image, or a pair's two frames through the same trunk, features
# concatenated), Linear-hidden, ReLU, Linear-out: `python train.py data=kitti model=resnet [model.weights=imagenet]`.
# Options (depth, weights, freeze_bn, hidden, input_mean, input_std) and defaults: rotlearn/config_schema.py
# ResNetConfig; conventions (pairs, grey frames, ImageNet normalisation, the weights' cache): docs/models.md.
# The learning rate stays train.yaml's (5e-4, not tuned for this network; data=kitti's CNN sets its own).
defaults:
  - /schema/model/resnet@_here_
  - _self_

# The normalisation the data module applies, (x / 255 - data.mean) / data.std, which the network maps to
# ImageNet's; data without them (points) gets the schema's defaults and fails on its input shape instead.
input_mean: ${oc.select:data.mean,0.45}
input_std: ${oc.select:data.std,0.25}
