"""The image-pair CNN of the paper's KITTI and MAV experiments (the paper, section VI-C)."""
from __future__ import annotations

import math
from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from rotlearn.config_schema import CNN_CHANNELS, CNN_HIDDEN, CnnConfig
from rotlearn.models.registry import MODELS

#: ``model.norm`` options: the normalisation layer between each conv and its PReLU.
NORMS = ("none", "batch", "group", "layer")
#: Channels per group of ``norm=group``: at 64 px the last units are 1 x 1, so a group must span channels.
GROUP_SIZE = 16


class BatchNorm(nn.BatchNorm2d):
    """BatchNorm2d that normalises a training batch of one sample (an epoch's last batch, the loaders keep
    it) with the running statistics, without updating them: one sample's statistics over a 1 x 1 map
    (the last units at 64 px) are undefined and BatchNorm2d raises."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.training and x.shape[0] == 1:
            return F.batch_norm(x, self.running_mean, self.running_var, self.weight, self.bias, False, 0.0, self.eps)
        return super().forward(x)


def norm_layer(norm: str, channels: int) -> nn.Module:
    """The ``model.norm`` layer (batch, group, layer) for ``channels`` feature maps."""
    if norm == "batch":
        return BatchNorm(channels)
    if norm == "group":
        return nn.GroupNorm(math.gcd(channels, max(1, channels // GROUP_SIZE)), channels)
    if norm == "layer":
        return nn.GroupNorm(1, channels)
    raise ValueError(f"model.norm={norm!r} is not valid; allowed: {', '.join(NORMS)}")


@MODELS.register("cnn")
class CNN(nn.Module):
    """Conv2d(k3, s2, p1) [+ norm] + PReLU units, flatten, Linear-hidden, PReLU, Linear-out.

    Input: (B, C, H, W), the two frames of a pair stacked on the channel axis.
    Output: (B, out_dim).

    Args:
        out_dim: outputs (the representation's number of parameters).
        input_shape: (C, H, W) of one sample, from the data module; the width of the flattened
            features is computed from it, so any image size works (e.g. 64 for quick CPU runs).
        channels: output channels of the conv units (paper: 64, 128, 256, 512, 1024, 1024, 1024).
        hidden: width of the hidden linear layer (paper: 512).
        init: ``kaiming`` (default): weights Kaiming-normal for the PReLU slope 0.25, biases 0, so that
            the output depends on the input from the start; ``torch``: PyTorch's default init, under
            which seven stacked units shrink the input's effect on the output to about 1e-5 of the
            bias's and a rep=A model stays at the mean rotation for hundreds of steps.
        dropout: probability of nn.Dropout on the flattened features, before the hidden linear layer;
            0 (default, the paper): no dropout module, the network of the paper exactly.
        norm: a normalisation layer after each conv: ``batch`` (default, rotlearn's recipe:
            BatchNorm2d, batch statistics in training and running ones in eval mode, so an eval-mode
            output depends on its own input only, and a corrupted input's shift in contrast reaches the
            output), ``none`` (the paper: no layer, the same modules and parameters as before the option
            existed), ``group`` (GroupNorm, groups of about 16 channels) or ``layer`` (GroupNorm, one
            group); the last two normalise each sample by its own statistics, in training and eval alike.
    """

    #: The value each option had before it existed, for checkpoints that lack it
    #: (``RotationModule.on_load_checkpoint`` fills them in): those were trained without normalisation layers.
    checkpoint_defaults = {"norm": "none"}

    def __init__(self, out_dim: int, input_shape: Sequence[int],
                 channels: Sequence[int] = CNN_CHANNELS, hidden: int = CNN_HIDDEN,
                 init: str = CnnConfig.init, dropout: float = CnnConfig.dropout, norm: str = CnnConfig.norm):
        super().__init__()
        input_shape = tuple(int(v) for v in input_shape)
        if len(input_shape) != 3 or min(input_shape) <= 0:
            raise ValueError(f"CNN needs input_shape (C, H, W) with positive sizes, got {input_shape}")
        if out_dim <= 0 or hidden <= 0 or not channels:
            raise ValueError(f"CNN needs out_dim > 0, hidden > 0 and conv channels, got {out_dim}, {hidden}, {channels}")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"model.dropout={dropout!r} is not valid; it must be in [0, 1)")
        c, h, w = input_shape
        layers: list[nn.Module] = []
        for width in channels:
            layers.append(nn.Conv2d(c, int(width), kernel_size=3, stride=2, padding=1))
            if norm != "none":
                layers.append(norm_layer(norm, int(width)))
            layers.append(nn.PReLU())
            c = int(width)
            h, w = (h - 1) // 2 + 1, (w - 1) // 2 + 1
        self.features = nn.Sequential(*layers, nn.Flatten())
        self.flat_dim = c * h * w
        self.dropout = nn.Dropout(dropout) if dropout > 0 else nn.Identity()
        self.head = nn.Sequential(nn.Linear(self.flat_dim, hidden), nn.PReLU(), nn.Linear(hidden, out_dim))
        self.input_shape = input_shape
        if init == "kaiming":
            for m in self.modules():
                if isinstance(m, (nn.Conv2d, nn.Linear)):
                    nn.init.kaiming_normal_(m.weight, a=0.25, nonlinearity="leaky_relu")
                    nn.init.zeros_(m.bias)
        elif init != "torch":
            raise ValueError(f"model.init={init!r} is not valid; allowed: kaiming, torch")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4 or tuple(x.shape[1:]) != self.input_shape:
            raise ValueError(f"CNN expects (B, {', '.join(map(str, self.input_shape))}) images, got {tuple(x.shape)}")
        return self.head(self.dropout(self.features(x)))
