"""The representation registry, the base class of every representation and the belief interface.

A :class:`Representation` maps ``(..., n_params)`` network outputs to rotation matrices and unit
quaternions (xyzw). A :class:`BeliefRepresentation` (``has_belief = True``) also defines a probability
density over SO(3): ``mode``, ``log_prob``, ``entropy``, ``sample``, ``hdr_mass`` and ``dispersion`` (the
score dispersion thresholding ranks by). Densities and entropies are with respect to the Haar measure of
SO(3) normalised to total mass 1, so the uniform belief has ``log_prob = 0`` and ``entropy = 0`` and
concentrated beliefs have negative entropy. Every belief method takes ``scale`` (> 0, a float or a tensor
broadcastable to the batch shape): the belief at a different concentration (temperature calibration);
each belief says what its ``scale`` multiplies, and its mode does not depend on it. Nothing here assumes
a particular family: the Bingham beliefs (``A``, ``fisher``) live in :mod:`.bingham`.
"""
from __future__ import annotations

import torch

from rotlearn.registry import Registry
from rotlearn.so3 import angular_distance, rotmat_to_unitquat

REPRESENTATIONS: Registry["Representation"] = Registry("representation")


class Representation:
    """Base class. Subclasses set ``n_params`` and implement ``to_rotmat`` and ``from_rotmat``."""

    n_params: int
    #: True when the representation defines a belief over SO(3) (a :class:`BeliefRepresentation`).
    has_belief: bool = False
    #: A belief whose point-loss training is another thing's (e.g. ``"its mode is rep=A's"``): with a point loss it
    #: is refused before training, naming this. None: a point loss trains this representation.
    point_loss_trains_only: str | None = None

    @property
    def name(self) -> str:
        return type(self).registry_name  # type: ignore[attr-defined]

    def to_rotmat(self, x: torch.Tensor) -> torch.Tensor:
        """(..., n_params) -> (..., 3, 3) rotation matrices."""
        raise NotImplementedError

    def to_unitquat(self, x: torch.Tensor) -> torch.Tensor:
        """(..., n_params) -> (..., 4) unit quaternions, xyzw, ``w >= 0``."""
        return rotmat_to_unitquat(self.to_rotmat(x))

    def from_rotmat(self, R: torch.Tensor) -> torch.Tensor:
        """(..., 3, 3) rotation matrices -> (..., n_params), a parameter vector representing ``R``."""
        raise NotImplementedError

    # The belief methods (documented on BeliefRepresentation): a point representation refuses them.
    def _no_belief(self, method: str):
        raise TypeError(f"representation {self.name!r} defines no belief; {method}() needs a representation "
                        f"with a belief (rep={'|'.join(belief_representations())})")

    def mode(self, x: torch.Tensor) -> torch.Tensor:
        self._no_belief("mode")

    def log_prob(self, x: torch.Tensor, R: torch.Tensor, scale=1.0) -> torch.Tensor:
        self._no_belief("log_prob")

    def log_normalizer(self, x: torch.Tensor, scale=1.0) -> torch.Tensor:
        self._no_belief("log_normalizer")

    def entropy(self, x: torch.Tensor, scale=1.0) -> torch.Tensor:
        self._no_belief("entropy")

    def sample(self, x: torch.Tensor, n: int, generator: torch.Generator | None = None, scale=1.0) -> torch.Tensor:
        self._no_belief("sample")

    def hdr_mass(self, x: torch.Tensor, R: torch.Tensor, n_samples: int = 1024,
                 generator: torch.Generator | None = None, scale=1.0) -> torch.Tensor:
        self._no_belief("hdr_mass")

    def dispersion(self, x: torch.Tensor, scale=1.0) -> torch.Tensor:
        self._no_belief("dispersion")

    def _check(self, x: torch.Tensor) -> None:
        if x.shape[-1] != self.n_params:
            raise ValueError(f"representation {self.name!r} expects {self.n_params} parameters in the last dimension, got shape {tuple(x.shape)}")

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_params={self.n_params})"



def belief_representations() -> list[str]:
    """Names of the registered representations that define a belief (``has_belief``), sorted."""
    return [n for n in REPRESENTATIONS.names() if REPRESENTATIONS.get(n).has_belief]


class BeliefRepresentation(Representation):
    """A representation with a belief over SO(3); subclasses implement the density's methods.

    ``x`` is (..., n_params); where a method also takes rotation matrices ``R`` (..., 3, 3), the two
    batch shapes broadcast. Required: ``log_prob``, ``entropy``, ``sample``, ``dispersion``; ``mode``
    defaults to ``to_rotmat`` and ``hdr_mass`` to a Monte Carlo estimate from ``sample`` and ``log_prob``.
    """

    has_belief = True

    def mode(self, x: torch.Tensor) -> torch.Tensor:
        """(..., n_params) -> (..., 3, 3) the most probable rotation, ``to_rotmat(x)`` (independent of ``scale``)."""
        return self.to_rotmat(x)

    def log_prob(self, x: torch.Tensor, R: torch.Tensor, scale=1.0) -> torch.Tensor:
        """(..., n_params), (..., 3, 3) -> (...,) log density of ``R`` (Haar-normalised; uniform: 0)."""
        raise NotImplementedError

    def entropy(self, x: torch.Tensor, scale=1.0) -> torch.Tensor:
        """(..., n_params) -> (...,) differential entropy (nats, Haar-normalised): uniform 0, concentrated < 0."""
        raise NotImplementedError

    def sample(self, x: torch.Tensor, n: int, generator: torch.Generator | None = None, scale=1.0) -> torch.Tensor:
        """(..., n_params) -> (..., n, 3, 3) rotations drawn from the belief (no gradient); ``generator`` on ``x``'s device."""
        raise NotImplementedError

    def dispersion(self, x: torch.Tensor, scale=1.0) -> torch.Tensor:
        """(..., n_params) -> (...,) the belief's spread as DT scores it: lower = more certain."""
        raise NotImplementedError

    def belief_summary(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """(..., n_params) -> ``{"dispersion": (...,), "entropy": (...,)}``, the per-sample quantities the
        evaluation reports and the OOD methods score; a belief computes them from one shared solve by
        overriding this (the Bingham beliefs: one eigen-solve of ``A``). Values equal the methods'."""
        return {"dispersion": self.dispersion(x), "entropy": self.entropy(x)}

    def mode_angle_quantile(self, x: torch.Tensor, level: float, n_samples: int = 256,
                            generator: torch.Generator | None = None, mode: torch.Tensor | None = None) -> torch.Tensor:
        """(..., n_params) -> (...,) the ``level``-quantile of the angle (radians) between a rotation drawn from the
        belief and its mode: the radius of the ball about the mode that holds ``level`` of the mass.

        Here by Monte Carlo over ``n_samples`` draws from ``generator`` (a belief with the law of that angle
        overrides it: the Bingham beliefs, exactly). ``mode``: (..., 3, 3) :meth:`mode` when already computed.
        """
        with torch.no_grad():
            mode = self.mode(x) if mode is None else mode
            draws = self.sample(x, n_samples, generator=generator)  # (..., n, 3, 3)
            angles = angular_distance(draws, mode.unsqueeze(-3).to(draws.dtype).expand_as(draws))
            return torch.quantile(angles.double(), level, dim=-1).to(x.dtype)

    def hdr_mass(self, x: torch.Tensor, R: torch.Tensor, n_samples: int = 1024,
                 generator: torch.Generator | None = None, scale=1.0) -> torch.Tensor:
        """(..., n_params), (..., 3, 3) -> (...,) the belief's mass of the region denser than ``R``.

        ``P(p(X) >= p(R))``, ``X`` from the belief, from ``n_samples`` samples (standard error <= 0.5 /
        sqrt(n_samples)); uniform on [0, 1] for calibrated targets.
        """
        batch = torch.broadcast_shapes(x.shape[:-1], R.shape[:-2])
        x = x.expand(*batch, x.shape[-1])
        draws = self.sample(x, n_samples, generator=generator, scale=scale)
        with torch.no_grad():
            at_draws = self.log_prob(x.unsqueeze(-2), draws, scale=_unsqueezed(scale))
            at_target = self.log_prob(x, R.to(x.dtype), scale=scale)
        return (at_draws >= at_target.unsqueeze(-1)).to(x.dtype).mean(-1)


def value_key(x: torch.Tensor) -> tuple:
    """What identifies the values of ``x`` while ``x`` is held (its memory, shape, strides, dtype, device and,
    outside inference mode, its version counter): the key of a representation's memo of its last input."""
    return (x.data_ptr(), x.shape, x.stride(), x.dtype, x.device, None if x.is_inference() else x._version)


def _unsqueezed(scale):
    """A per-sample ``scale`` tensor (...,) broadcast against (..., n) draws; a float as it is."""
    return scale if isinstance(scale, (int, float)) else torch.as_tensor(scale).unsqueeze(-1)


def build_representation(name: str, **kwargs) -> Representation:
    """Build the representation registered as ``name`` (any ``rep`` option, e.g. quat, 6D, A, fisher)."""
    return REPRESENTATIONS.build(name, **kwargs)
