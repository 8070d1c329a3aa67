# Image-pair CNN of the paper, section VI-C: 7 units Conv2d(k3, s2, p1) + PReLU, Linear-512, PReLU, Linear-out.
# Input channels and image size come from the data module (input_shape).
# Options (channels, hidden, init, dropout) and defaults: rotlearn/config_schema.py CnnConfig.
defaults:
  - /schema/model/cnn@_here_
  - _self_
