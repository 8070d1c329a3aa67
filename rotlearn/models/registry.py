"""The network registry. A network is built as ``MODELS.build(name, out_dim=n_params, **cfg)``."""
from __future__ import annotations

from torch import nn

from rotlearn.registry import Registry

MODELS: Registry[nn.Module] = Registry("model")


def build_model(name: str, out_dim: int, **kwargs) -> nn.Module:
    """Build network ``name`` with ``out_dim`` outputs (the representation's ``n_params``)."""
    return MODELS.build(name, out_dim=out_dim, **kwargs)
