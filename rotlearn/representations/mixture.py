"""rep ``A_mix``: a mixture of ``k`` Bingham beliefs of rep A (after Deng et al., Deep Bingham Networks, IJCV 2022).

Parameters. ``x`` (..., n_params) is ``k`` blocks, one per component: rep A's parameters (10, or 11 with
``concentration=log``: :class:`rotlearn.representations.SymmetricMatrix`) followed by the component's
mixture logit, so ``n_params = 11 k`` (``12 k``). Component ``j`` has the Bingham matrix ``A_j`` of its
block and weight ``w_j = softmax(logits)_j``.

Density (w.r.t. the Haar measure of SO(3) of mass 1, as every belief of :mod:`rotlearn.representations`):
``log p(R) = logsumexp_j (log w_j + log p_j(R))`` with each component's exact Bingham log-density
(``-q^T A_j q`` minus the normaliser of :mod:`rotlearn.so3.bingham_normalizer`).
``scale`` multiplies every component's ``A_j`` (the weights do not change). With ``k = 1`` the belief is
rep A's belief of the first 10 (11) parameters exactly.

- ``mode``: the most probable of the component modes: each ``A_j``'s min-eigenvector (the A layer) is a
  candidate and the one where the *mixture* density is highest wins (overlapping components count). It
  is the mixture's mode when the components are well separated or alike; it is computed at ``scale = 1``.
- ``sample``: exact: a component from the weights, then a Bingham draw from it.
- ``entropy``: Monte Carlo, ``-mean log p(X)`` over ``entropy_samples`` draws ``X`` from the belief with a
  fixed seed (the same value on every call; no gradient); standard error ``std(log p(X)) / sqrt(n)``.
- ``dispersion`` (the DT score): ``-log p(mode)``, minus the log peak density (lower = more certain):
  deterministic, so that thresholds fitted as quantiles are not blurred by Monte Carlo noise, and it
  falls as mass spreads over several modes as well as when each mode widens (docs/belief.md).
- ``hdr_mass``: the interface's Monte Carlo default (samples and ``log_prob``).

Cost. The ``k`` normalisers of a belief dominate its evaluation (about 25 us each on one CPU core, against
1-2 us for an eigen-solve), and a batch asks for them several times (the training loss and the mode of
``train/err_mean_deg``; the log-likelihood, mode, dispersion and entropy of an evaluation). At ``scale = 1``
the normalisers of the last ``x`` are therefore kept (``x`` held with them, both without a graph, ``x``
recognised by its memory, shape, strides and version, as :meth:`rotlearn.representations.ImplicitPDF.grid_logits`
does) and reused by every later call on the same values that needs no gradient through them; a call that
needs one (a loss on ``x`` requiring grad) computes them afresh, so that each backward pass has its own graph.

Training (``loss=nll``). A mixture fitted by its likelihood alone tends to collapse: components that start
alike get alike gradients, and on a symmetric object's 12 targets every component stays at the uniform
belief, the best single Bingham there (docs/belief.md, the toy problem). ``loss=nll`` therefore adds
``wta_weight`` times the winner-takes-all term :meth:`winner_nll` (Deng et al.'s recipe, kept on for the
whole run): the target's nearest component (by its mode) is trained on it at full strength, with its
weight, as in multiple-hypothesis prediction; the term bounds the mixture's negative log-likelihood from
above and equals it once the winner holds the target's whole responsibility (with ``k = 1`` the loss is
``1 + wta_weight`` times rep A's).
"""
from __future__ import annotations

import torch

from rotlearn.options import AMixRep
from rotlearn.representations.base import REPRESENTATIONS, BeliefRepresentation, value_key
from rotlearn.representations.bingham import SymmetricMatrix, _scaled
from rotlearn.so3 import bingham_sample, log_bingham_normalizer, rotmat_to_unitquat, symmat_eigvals, unitquat_to_rotmat
from rotlearn.so3.bingham_normalizer import LOG_AREA_S3

#: The seed of the Monte Carlo entropy's draws (fixed: the entropy of a belief is the same on every call).
ENTROPY_SEED = 0


@REPRESENTATIONS.register("A_mix")
class BinghamMixture(BeliefRepresentation):
    """A mixture of ``k`` rep-A Bingham beliefs with softmax weights (module docstring for the layout).

    Args:
        k: the number of components (>= 1).
        solver, gap_eps_rel, concentration: each component's options, as rep ``A``'s.
        entropy_samples: the Monte Carlo draws of :meth:`entropy` (>= 2).
        wta_weight: the weight (>= 0) of :meth:`winner_nll` in ``loss=nll`` (0: the likelihood alone).
    """

    point_loss_trains_only = "the mode of its densest component, a point regressor"

    def __init__(self, k: int = AMixRep.k, solver: str = AMixRep.solver, gap_eps_rel: float = AMixRep.gap_eps_rel,
                 concentration: str = AMixRep.concentration, entropy_samples: int = AMixRep.entropy_samples,
                 wta_weight: float = AMixRep.wta_weight):
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ValueError(f"rep.k must be an integer >= 1, got {k!r}")
        if isinstance(entropy_samples, bool) or not isinstance(entropy_samples, int) or entropy_samples < 2:
            raise ValueError(f"rep.entropy_samples must be an integer >= 2, got {entropy_samples!r}")
        if not wta_weight >= 0:
            raise ValueError(f"rep.wta_weight must be >= 0, got {wta_weight!r}")
        self.component = SymmetricMatrix(solver, gap_eps_rel, concentration)
        self.k, self.entropy_samples, self.wta_weight = k, entropy_samples, float(wta_weight)
        self.n_params = k * (self.component.n_params + 1)
        self._memo: tuple | None = None  # (x, value_key(x), log normalisers): the module docstring's "Cost"

    def components(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(..., n_params) -> the components' rep-A parameters (..., k, 10 or 11) and log-weights (..., k)."""
        self._check(x)
        blocks = x.unflatten(-1, (self.k, self.component.n_params + 1))
        return blocks[..., :-1], torch.log_softmax(blocks[..., -1], dim=-1)

    def component_matrices(self, x: torch.Tensor, scale=1.0) -> tuple[torch.Tensor, torch.Tensor]:
        """(..., n_params) -> the components' Bingham matrices ``scale * A_j`` (..., k, 4, 4) and log-weights (..., k)."""
        theta, log_w = self.components(x)
        A = self.component.belief_matrix(theta)
        if not isinstance(scale, (int, float)):
            scale = torch.as_tensor(scale, dtype=A.dtype, device=A.device).unsqueeze(-1)  # per sample -> per component
        return _scaled(A, scale), log_w

    def _terms(self, x: torch.Tensor, scale=1.0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(..., n_params) -> the matrices ``scale * A_j`` (..., k, 4, 4), log-weights (..., k) and
        :meth:`component_log_normalizers` (..., k), the last reused where they may be (module docstring, "Cost")."""
        A, log_w = self.component_matrices(x, scale)
        needs_grad = torch.is_grad_enabled() and (x.requires_grad or A.requires_grad)
        key = value_key(x) if isinstance(scale, (int, float)) and scale == 1 else None
        if key is not None and not needs_grad and self._memo is not None and self._memo[1] == key:
            return A, log_w, self._memo[2]
        log_c = log_bingham_normalizer(-symmat_eigvals(A)) - LOG_AREA_S3
        if key is not None:  # without graphs: only calls that need no gradient read it (and a deepcopy can copy it)
            self._memo = (x.detach(), key, log_c.detach())
        return A, log_w, log_c

    @staticmethod
    def _joint_q(A: torch.Tensor, log_w: torch.Tensor, log_c: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """Matrices (..., k, 4, 4), log-weights and log-normalisers (..., k) of the components, unit quaternions
        (..., 4) -> (..., k) ``log w_j + log p_j = log w_j - q^T A_j q - log c_j`` (broadcast: many rotations per
        belief cost no normaliser)."""
        q = q.to(A.dtype).unsqueeze(-2)
        return log_w - torch.einsum("...i,...ij,...j->...", q, A, q) - log_c

    def joint_log_probs(self, x: torch.Tensor, R: torch.Tensor, scale=1.0) -> torch.Tensor:
        """(..., n_params), (..., 3, 3) -> (..., k) ``log w_j + log p_j(R)`` per component (Haar-normalised)."""
        return self._joint_q(*self._terms(x, scale), rotmat_to_unitquat(R))

    def log_prob(self, x: torch.Tensor, R: torch.Tensor, scale=1.0) -> torch.Tensor:
        """(..., n_params), (..., 3, 3) -> (...,) ``logsumexp_j (log w_j + log p_j(R))`` (Haar-normalised; uniform: 0)."""
        return torch.logsumexp(self.joint_log_probs(x, R, scale), dim=-1)

    def component_log_normalizers(self, x: torch.Tensor, scale=1.0) -> torch.Tensor:
        """(..., n_params) -> (..., k) each component's ``log int_SO(3) exp(-q^T (scale A_j) q) dR`` (Haar
        measure of mass 1): ``log p_j(R) = -q^T A_j q - component_log_normalizers(x)_j``."""
        return self._terms(x, scale)[2]

    def log_normalizer(self, x: torch.Tensor, scale=1.0) -> torch.Tensor:
        """Refused: a mixture's density ``sum_j w_j exp(-q^T A_j q) / c_j`` has no single normaliser."""
        raise TypeError(f"representation {self.name!r} is a mixture of {self.k} Bingham beliefs: it has one "
                        "normaliser per component, not one for the belief; use component_log_normalizers(x) "
                        "(..., k) for the components' and log_prob(x, R) for the mixture's normalised density")

    def component_modes(self, x: torch.Tensor) -> torch.Tensor:
        """(..., n_params) -> (..., k, 4) each component's mode, its A's min-eigenvector (xyzw, ``w >= 0``)."""
        theta, _ = self.components(x)
        return self.component.to_unitquat(theta)

    def to_unitquat(self, x: torch.Tensor) -> torch.Tensor:
        """(..., n_params) -> (..., 4) the mode (xyzw, ``w >= 0``): the component mode of highest mixture density."""
        modes = self.component_modes(x)
        with torch.no_grad():
            A, log_w, log_c = self._terms(x.detach())
            at_modes = torch.logsumexp(self._joint_q(A.unsqueeze(-4), log_w.unsqueeze(-2), log_c.unsqueeze(-2),
                                                     modes.detach()), -1)  # (..., k)
            best = at_modes.argmax(-1)
        return torch.gather(modes, -2, best[..., None, None].expand(*best.shape, 1, 4)).squeeze(-2)

    def winner_nll(self, x: torch.Tensor, R: torch.Tensor, joint: torch.Tensor | None = None) -> torch.Tensor:
        """(..., n_params), (..., 3, 3) -> (...,) ``-log(w_j p_j(R))`` of the component ``j`` whose mode is
        nearest ``R`` (largest ``|<q_j, q(R)>|``): the winner-takes-all term (>= the mixture's ``-log p(R)``).
        ``joint``: :meth:`joint_log_probs` of ``x`` and ``R`` where already computed."""
        joint = self.joint_log_probs(x, R) if joint is None else joint
        q = rotmat_to_unitquat(R).to(joint.dtype)
        with torch.no_grad():
            winner = (self.component_modes(x.detach()) * q.unsqueeze(-2)).sum(-1).abs().argmax(-1, keepdim=True)
        return -torch.gather(joint, -1, winner.expand(*joint.shape[:-1], 1)).squeeze(-1)

    def training_nll(self, x: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
        """(..., n_params), (..., 3, 3) -> (...,) what ``loss=nll`` minimises: ``-log p(R)`` plus ``wta_weight``
        times :meth:`winner_nll`, from one evaluation of the components."""
        joint = self.joint_log_probs(x, R)
        nll = -torch.logsumexp(joint, dim=-1)
        return nll + self.wta_weight * self.winner_nll(x, R, joint) if self.wta_weight else nll

    def to_rotmat(self, x: torch.Tensor) -> torch.Tensor:
        """(..., n_params) -> (..., 3, 3) the mode (:meth:`to_unitquat`)."""
        return unitquat_to_rotmat(self.to_unitquat(x))

    def from_rotmat(self, R: torch.Tensor) -> torch.Tensor:
        """(..., 3, 3) -> (..., n_params): every component rep A's ``from_rotmat(R)``, equal weights (mode ``R``)."""
        theta = self.component.from_rotmat(R)
        block = torch.cat([theta, torch.zeros_like(theta[..., :1])], -1)
        return block.unsqueeze(-2).expand(*block.shape[:-1], self.k, block.shape[-1]).flatten(-2)

    @torch.no_grad()
    def sample(self, x: torch.Tensor, n: int, generator: torch.Generator | None = None, scale=1.0) -> torch.Tensor:
        """(..., n_params) -> (..., n, 3, 3) exact draws: a component from the weights, then its Bingham law.

        No gradient; ``generator`` must live on ``x``'s device.
        """
        A, log_w = self.component_matrices(x, scale)
        batch = log_w.shape[:-1]
        weights = log_w.exp().reshape(-1, self.k)
        chosen = torch.multinomial(weights, n, replacement=True, generator=generator).reshape(*batch, n)
        A_chosen = torch.gather(A, -3, chosen[..., None, None].expand(*chosen.shape, 4, 4))  # (..., n, 4, 4)
        q = bingham_sample(A_chosen, 1, generator=generator).squeeze(-2)
        return unitquat_to_rotmat(q)

    @torch.no_grad()
    def entropy_estimate(self, x: torch.Tensor, scale=1.0, n: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(..., n_params) -> the Monte Carlo entropy (...,) and its standard error (...,), from ``n``
        (default ``entropy_samples``) draws seeded with :data:`ENTROPY_SEED`."""
        n = self.entropy_samples if n is None else n
        generator = torch.Generator(device=x.device).manual_seed(ENTROPY_SEED)
        draws = self.sample(x, n, generator=generator, scale=scale)
        A, log_w, log_c = self._terms(x, scale)
        lp = torch.logsumexp(self._joint_q(A.unsqueeze(-4), log_w.unsqueeze(-2), log_c.unsqueeze(-2),
                                           rotmat_to_unitquat(draws)), -1)  # (..., n)
        return -lp.mean(-1), lp.std(-1) / n ** 0.5

    def entropy(self, x: torch.Tensor, scale=1.0) -> torch.Tensor:
        """(..., n_params) -> (...,) differential entropy (nats, Haar-normalised) by Monte Carlo
        (:meth:`entropy_estimate`: ``entropy_samples`` seeded draws; no gradient)."""
        return self.entropy_estimate(x, scale)[0]

    def dispersion(self, x: torch.Tensor, scale=1.0) -> torch.Tensor:
        """(..., n_params) -> (...,) ``-log p(mode)`` of the belief at ``scale`` (lower = more certain; the
        uniform belief: 0)."""
        return -self.log_prob(x, self.mode(x), scale=scale)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(k={self.k}, n_params={self.n_params})"
