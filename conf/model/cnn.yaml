# @package _global_
# Image-pair CNN of the paper, section VI-C: 7 units Conv2d(k3, s2, p1) [+ norm] + PReLU, Linear-512, PReLU,
# Linear-out. Input channels and image size come from the data module (input_shape).
# Options (channels, hidden, init, dropout, norm) and defaults: rotlearn/config_schema.py CnnConfig.
# rotlearn's recipe for image data (docs/recipes.md): model.norm=batch (the schema's default) and Adam at
# lr 2e-3, set here because data=kitti / data=mav select this network; the paper's CNN (model.norm=none)
# trains at its own rates, pinned in experiment=kitti_table1 (5e-4) and mav_fig8 (1e-4).
defaults:
  - /schema/model/cnn@model
  - _self_

optim:
  lr: 2.0e-3
