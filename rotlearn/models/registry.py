"""The network registry. A network is built as ``MODELS.build(name, out_dim=n_params, **cfg)``."""
from __future__ import annotations

import inspect

from torch import nn

from rotlearn.registry import Registry

MODELS: Registry[nn.Module] = Registry("model")


def build_model(name: str, out_dim: int, **kwargs) -> nn.Module:
    """Build network ``name`` with ``out_dim`` outputs (the representation's ``n_params``)."""
    return MODELS.build(name, out_dim=out_dim, **kwargs)


def with_versioned_options(name: str, kwargs: dict | None) -> dict:
    """``kwargs`` with every option of network ``name`` that older checkpoints lack (its class's
    ``checkpoint_defaults``) set explicitly, to its current default where not given, so that a checkpoint
    saved with these hyperparameters always records it."""
    cls = MODELS.get(name)
    defaults = inspect.signature(cls).parameters
    return {**{k: defaults[k].default for k in getattr(cls, "checkpoint_defaults", {})}, **(kwargs or {})}
