"""A network output together with its representation, with the derived rotations cached."""
from __future__ import annotations

from functools import cached_property

import torch

from rotlearn.representations import Representation


class RotationPrediction:
    """Network outputs ``params`` (B, n_params) read through ``rep``; rotations computed once.

    Losses and metrics take this object so that the rotation matrix (an eigen-solve for A) is not
    recomputed for each of them.
    """

    def __init__(self, rep: Representation, params: torch.Tensor):
        self.rep = rep
        self.params = params

    @cached_property
    def rotmat(self) -> torch.Tensor:
        """(B, 3, 3) rotation matrices."""
        return self.rep.to_rotmat(self.params)

    @cached_property
    def unitquat(self) -> torch.Tensor:
        """(B, 4) unit quaternions, xyzw, ``w >= 0``."""
        return self.rep.to_unitquat(self.params)

    def dispersion(self) -> torch.Tensor:
        """(B,) ``tr(Lambda)`` of the belief (``rep.has_belief`` only; a ``TypeError`` otherwise)."""
        return self.rep.dispersion(self.params)
