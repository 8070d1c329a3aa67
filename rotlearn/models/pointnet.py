"""The PointNet-like network of the paper's point-cloud experiments (the paper, sections VI-A and VI-B)."""
from __future__ import annotations

import torch
from torch import nn

from rotlearn.config_schema import POINTNET_HEAD_CHANNELS, POINTNET_POINT_CHANNELS, PointNetConfig
from rotlearn.models.fused import PReLU, linear_max_pool
from rotlearn.models.registry import MODELS


@MODELS.register("pointnet")
class PointNet(nn.Module):
    """Shared per-point MLP, global max-pool, MLP head.

    Input: (B, N, in_channels) points (for Wahba: the two clouds side by side, 6 channels).
    Output: (B, out_dim). The per-point layers are ``nn.Linear`` on the channel dimension, which is
    the same function as the paper's 1x1 ``Conv1d`` but runs as one matrix product.

    Args:
        out_dim: outputs (the representation's number of parameters).
        input_shape: the shape of one sample, ``(N, in_channels)`` (from the data module).
        point_channels: widths of the per-point layers (paper: 64, 128, 1024).
        head_channels: widths of the hidden head layers (paper: 256, 128).
        fused_pool: compute the last per-point layer and the max-pool as one fused op with a sparse
            backward (``rotlearn.models.fused``: the same function, several times faster on CPU);
            False runs ``nn.Linear`` then ``max``.
        dropout: probability of ``nn.Dropout`` before each hidden head layer (on the pooled features
            and between hidden layers), in [0, 1); 0 (default, the paper): no dropout modules, the
            same parameters (and names) and outputs as without the option.
    """

    def __init__(self, out_dim: int, input_shape: tuple[int, ...], point_channels=POINTNET_POINT_CHANNELS,
                 head_channels=POINTNET_HEAD_CHANNELS, fused_pool: bool = PointNetConfig.fused_pool,
                 dropout: float = PointNetConfig.dropout):
        super().__init__()
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"model.dropout={dropout!r} is not valid; it must be in [0, 1)")
        self.fused_pool = bool(fused_pool)
        if len(input_shape) != 2:
            raise ValueError(f"PointNet needs point data of shape (N, channels), got input_shape {tuple(input_shape)}")
        in_channels = int(input_shape[-1])
        layers: list[nn.Module] = []
        width = in_channels
        for i, c in enumerate(point_channels):
            layers.append(nn.Linear(width, c))
            if i < len(point_channels) - 1:
                layers.append(PReLU())
            width = c
        self.point_mlp = nn.Sequential(*layers)
        head: list[nn.Module] = []
        for c in head_channels:
            if dropout > 0:
                head.append(nn.Dropout(dropout))
            head += [nn.Linear(width, c), PReLU()]
            width = c
        head.append(nn.Linear(width, out_dim))
        self.head = nn.Sequential(*head)
        self.in_channels = in_channels

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        if points.ndim != 3 or points.shape[-1] != self.in_channels:
            raise ValueError(f"PointNet expects (B, N, {self.in_channels}) points, got {tuple(points.shape)}")
        if self.fused_pool:
            last = self.point_mlp[-1]
            features = linear_max_pool(self.point_mlp[:-1](points), last.weight, last.bias)
        else:
            # max() with indices: its backward scatters to the argmax only (amax's spreads over ties, ~2x slower).
            features = self.point_mlp(points).max(dim=1).values
        return self.head(features)
