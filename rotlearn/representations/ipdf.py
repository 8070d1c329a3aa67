"""Implicit-PDF (Murphy, Esteves, Jampani, Ramalingam & Makadia, ICML 2021): rep ``ipdf``.

The network outputs ``n_params = features`` numbers per input (its features ``x``); a scorer MLP of
this representation maps ``(x, R)`` to an unnormalised log density, the logit ``l(x, R)``. The belief is
the piecewise-constant density on the Voronoi cells of the points ``g`` of the equivolumetric grid ``G`` of
:mod:`rotlearn.so3.grids` (``N = 72 * 8^eval_grid`` points; each Voronoi cell's Haar volume is ``1 / N``
to within 2.5 % at level 1, less above) with the cell masses ``p = softmax(s l(x, G))``:

    log p(R) = s l(x, g(R)) - logsumexp_g(s l(x, g)) + log N     (Haar-normalised: uniform = 0)

with ``g(R)`` the grid point nearest to ``R`` and the temperature ``scale = s`` multiplying the logits
(``calibrate=temperature``). This is IPDF's evaluation (its code scores a ground truth by the grid
probability of the nearest grid point divided by the cell volume). The density never exceeds about
``log N`` (a belief sharper than the cells needs a finer grid: the change of the log-likelihood from ``N``
to ``8N`` points is measured in docs/belief.md), and a fitted temperature stays finite unless every
validation target lies in its belief's most probable cell (the logit at ``R`` itself, off the grid, would
let the likelihood grow without bound with ``s`` once the target scores above every grid point).
``entropy``, ``sample``, ``hdr_mass`` and ``dispersion`` are those of the same belief: ``entropy = -sum_g
p_g log(p_g N)``, samples are a cell drawn by its mass and a Haar-uniform point of it, and ``dispersion``
is that entropy (the belief has no concentration parameter; lower = more certain).
The mode is the grid's argmax refined by ``mode_refine_steps`` of gradient ascent on the logit in the
tangent space (independent of ``s``; no gradient flows through it, so a point loss cannot train ipdf). It
scores ``72 * 8^eval_grid`` pairs per input, so the representation declares ``costly_mode``: a training step
of RotationModule computes no training error (history.csv has no ``train/err_mean_deg`` column for ipdf);
validation and test report the mode's error.

Training (the paper's): in ``train()`` mode and for features that require a gradient (a training
step's), ``log_prob`` of a batch is the log-softmax of the target's logit among ``train_queries - 1``
fresh Haar-uniform rotations (shared by the batch) and the target, plus ``log train_queries``:
``loss=nll`` is the paper's cross-entropy. Otherwise (``eval()`` mode, Lightning's during validation
and test, or features without gradient, as every evaluation of stored outputs) it is the grid density
above, differentiable in the features where they require a gradient (call ``eval()`` for the grid
density of features that do).

The representation is an ``nn.Module``: assigned to a LightningModule it becomes a submodule, so the
scorer trains with the network, moves with it and is saved in and loaded from its checkpoints.
"""
from __future__ import annotations

import math
from typing import Callable, Sequence

import torch
from torch import nn

from rotlearn.errors import ConfigError
from rotlearn.options import IPDF_HIDDEN, IpdfRep
from rotlearn.representations.base import REPRESENTATIONS, BeliefRepresentation, value_key
from rotlearn.so3 import random_rotmat, rotvec_to_rotmat
from rotlearn.so3.grids import covering_radius_bound, so3_grid, so3_grid_cells, so3_grid_size, twist_spacing
from rotlearn.so3.random import random_rotvec_haar_ball

#: The coarsest evaluation grid: level 2 (4,608 points, covering radius 12.7 degrees); level 1 (576 points)
#: leaves 27 degrees between a rotation and the nearest grid point, wider than the beliefs ipdf learns.
MIN_EVAL_GRID = 2
#: The most (features, rotation) pairs scored at once, with or without gradient: a chunk's activations (4,096 x 256
#: hidden units, 4 MiB in float32) stay in cache; scoring a whole (100, 4,096) block at once was 1.8x slower forward
#: and backward, and 2**16-pair chunks 2.4x slower over a grid (one thread, docs/bench.md "Implicit-PDF").
PAIRS_PER_CHUNK = 2 ** 12


def _positive_int(value, key: str, minimum: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise ConfigError(f"{key} must be an integer >= {minimum}, got {value!r}")
    return value


def _checked_scale(scale, dtype: torch.dtype, device: torch.device):
    """``scale`` (> 0) as a float or a tensor of ``dtype`` (broadcastable to the batch shape)."""
    if isinstance(scale, (int, float)):
        if not scale > 0:
            raise ValueError(f"scale must be > 0, got {scale}")
        return float(scale)
    s = torch.as_tensor(scale, dtype=dtype, device=device)
    if not bool((s > 0).all()):
        raise ValueError(f"scale must be > 0 everywhere, got min {float(s.min())}")
    return s


def _times(scale, logits: torch.Tensor) -> torch.Tensor:
    """``scale * logits`` for a float or a (...,) tensor ``scale`` and (..., K) logits."""
    return logits * (scale if isinstance(scale, float) else scale[..., None])


@REPRESENTATIONS.register("ipdf")
class ImplicitPDF(BeliefRepresentation, nn.Module):
    """An MLP scorer of (features, rotation) pairs normalised over an equivolumetric SO(3) grid (module docstring).

    Args:
        features: the network's outputs per input (``n_params``), the scorer's input features.
        hidden: the scorer's hidden widths; its first layer adds a projection of the features to one of the
            rotation's encoding (``[r, sin(2^k pi r), cos(2^k pi r)]``, ``k < frequencies``, ``r`` R's 9 entries).
        frequencies: frequencies of the positional encoding (0: the 9 entries alone).
        train_queries: rotations of the training softmax: the target and ``train_queries - 1`` Haar draws.
        eval_grid: the level of the evaluation grid (``72 * 8^eval_grid`` points), >= :data:`MIN_EVAL_GRID`.
        mode_refine_steps: gradient-ascent steps of the mode after the grid argmax.
    """

    #: The mode (a grid argmax) passes no gradient: point losses and ``loss.chordal_weight`` are refused (RotationModule).
    differentiable_mode = False
    #: The mode scores the whole evaluation grid per input: RotationModule's training step logs no training error.
    costly_mode = True

    def __init__(self, features: int = IpdfRep.features, hidden: Sequence[int] = IPDF_HIDDEN,
                 frequencies: int = IpdfRep.frequencies, train_queries: int = IpdfRep.train_queries,
                 eval_grid: int = IpdfRep.eval_grid, mode_refine_steps: int = IpdfRep.mode_refine_steps):
        nn.Module.__init__(self)
        self.n_params = _positive_int(features, "rep.features", 1)
        hidden = list(hidden)
        if not hidden or not all(isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden):
            raise ConfigError(f"rep.hidden must be a non-empty list of integers >= 1, got {hidden!r}")
        self.frequencies = _positive_int(frequencies, "rep.frequencies", 0)
        self.train_queries = _positive_int(train_queries, "rep.train_queries", 2)
        if not isinstance(eval_grid, int) or isinstance(eval_grid, bool) or eval_grid < MIN_EVAL_GRID:
            raise ConfigError(f"rep.eval_grid must be a grid level >= {MIN_EVAL_GRID} (72 * 8^level points; "
                              f"level {MIN_EVAL_GRID}: {so3_grid_size(MIN_EVAL_GRID)}), got {eval_grid!r}")
        self.eval_grid = eval_grid
        self.mode_refine_steps = _positive_int(mode_refine_steps, "rep.mode_refine_steps", 0)
        self.feature_in = nn.Linear(self.n_params, hidden[0])
        self.rotation_in = nn.Linear(9 * (1 + 2 * self.frequencies), hidden[0], bias=False)
        layers: list[nn.Module] = [nn.ReLU()]
        for width_in, width_out in zip(hidden[:-1], hidden[1:]):
            layers += [nn.Linear(width_in, width_out), nn.ReLU()]
        layers.append(nn.Linear(hidden[-1], 1))
        self.scorer = nn.Sequential(*layers)
        self._grids: dict[tuple, torch.Tensor] = {}
        self._cached: tuple | None = None

    # ------------------------------------------------------------------------------------------
    # The scorer
    # ------------------------------------------------------------------------------------------

    @property
    def _dtype(self) -> torch.dtype:
        return self.feature_in.weight.dtype

    def encode(self, R: torch.Tensor) -> torch.Tensor:
        """(..., 3, 3) -> (..., 9 (1 + 2 frequencies)) positional encoding of the matrix entries (row-major)."""
        r = R.flatten(-2)
        parts = [r]
        for k in range(self.frequencies):
            parts += [torch.sin(2 ** k * math.pi * r), torch.cos(2 ** k * math.pi * r)]
        return torch.cat(parts, -1)

    def _head(self, hidden_in: torch.Tensor) -> torch.Tensor:
        return self.scorer(hidden_in).squeeze(-1)

    def logit(self, x: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
        """(..., n_params), (..., 3, 3) -> (...,) the unnormalised log density ``l(x, R)`` (broadcast batch shapes)."""
        self._check(x)
        return self._head(self.feature_in(x.to(self._dtype)) + self.rotation_in(self.encode(R.to(self._dtype))))

    def query_logits(self, x: torch.Tensor, queries: torch.Tensor) -> torch.Tensor:
        """(..., n_params), (K, 3, 3) -> (..., K) logits of every input at every query rotation.

        The queries are scored in chunks of at most :data:`PAIRS_PER_CHUNK` pairs (one query at least).
        """
        self._check(x)
        f = self.feature_in(x.to(self._dtype)).unsqueeze(-2)  # (..., 1, H)
        q = self.rotation_in(self.encode(queries.to(self._dtype)))  # (K, H)
        chunk = max(1, PAIRS_PER_CHUNK // max(1, f[..., 0, 0].numel()))
        return torch.cat([self._head(f + q[i:i + chunk]) for i in range(0, len(q), chunk)], -1)

    # ------------------------------------------------------------------------------------------
    # The grid and its logits
    # ------------------------------------------------------------------------------------------

    def grid(self, level: int | None = None, device: torch.device | str | None = None) -> torch.Tensor:
        """(72 * 8^level, 3, 3) the grid of ``level`` (default ``eval_grid``) in the scorer's dtype, cached."""
        level = self.eval_grid if level is None else level
        device = torch.device(device) if device is not None else self.feature_in.weight.device
        key = (level, device, self._dtype)
        if key not in self._grids:
            with torch.inference_mode(False):  # a plain tensor even when first built under inference mode
                self._grids[key] = so3_grid(level, dtype=torch.float64, device=device).to(self._dtype)
        return self._grids[key]

    def grid_logits(self, x: torch.Tensor, level: int | None = None) -> torch.Tensor:
        """(..., n_params) -> (..., N) logits on the grid of ``level`` (default ``eval_grid``), in ``x``'s dtype.

        Gradients flow to ``x`` when it requires them, never to the scorer's weights otherwise (the grid's
        normaliser trains in ``train()`` mode's queries instead; evaluating the outputs of a split builds no
        graph). Without gradient the last result is reused for the same values ``x`` (the same memory, shape
        and version, or a ``detach()`` of it: the evaluation asks for the mode, log-likelihood, entropy and HDR
        mass of one batch) while the scorer's weights are unchanged; ``x`` is held meanwhile.
        """
        level = self.eval_grid if level is None else level
        cacheable = not (torch.is_grad_enabled() and x.requires_grad)
        if cacheable:
            key = (level, value_key(x), self._weights_state())
            if self._cached is not None and self._cached[1] == key:
                return self._cached[2]
        with torch.set_grad_enabled(not cacheable):
            logits = self.query_logits(x, self.grid(level, x.device)).to(x.dtype)
        self._cached = (x, key, logits) if cacheable else None
        return logits

    def _weights_state(self) -> tuple:
        return tuple((p.data_ptr(), None if p.is_inference() else p._version) for p in self.parameters())

    def cell_masses(self, x: torch.Tensor, scale=1.0) -> torch.Tensor:
        """(..., n_params) -> (..., N) the belief's mass of each cell of the evaluation grid, ``softmax(s l(x, G))``."""
        logits = self.grid_logits(x)
        return torch.softmax(_times(_checked_scale(scale, logits.dtype, logits.device), logits), -1)

    # ------------------------------------------------------------------------------------------
    # The belief interface
    # ------------------------------------------------------------------------------------------

    def log_prob(self, x: torch.Tensor, R: torch.Tensor, scale=1.0) -> torch.Tensor:
        """(..., n_params), (..., 3, 3) -> (...,) log density (Haar-normalised; uniform: 0).

        The piecewise-constant belief of the evaluation grid at the grid point nearest to ``R`` (module docstring),
        differentiable in ``x``; in ``train()`` mode for ``x`` requiring a gradient, the training estimate.
        """
        s = _checked_scale(scale, x.dtype, x.device)
        if self.training and torch.is_grad_enabled() and x.requires_grad:
            return self._training_log_prob(x, R, s)
        log_cells = torch.log_softmax(_times(s, self.grid_logits(x)), -1) + math.log(so3_grid_size(self.eval_grid))
        return self._at_cells(log_cells, R)

    def nearest_grid_point(self, R: torch.Tensor) -> torch.Tensor:
        """(..., 3, 3) -> (...,) the index of the evaluation grid's point nearest to each rotation (the largest
        ``tr(g^T R)``, in the scorer's dtype), in chunks of about 2^20 (rotation, point) pairs written into one
        reused buffer (a new product per chunk let the process grow past 24 GiB on 160,000 float64 rotations)."""
        points_t = self.grid(device=R.device).flatten(-2).T.contiguous()  # (9, N)
        r = R.reshape(-1, 9).to(points_t.dtype)
        index = torch.empty(len(r), dtype=torch.long, device=R.device)
        chunk = max(1, 2 ** 20 // points_t.shape[1])
        products = torch.empty(min(chunk, len(r)), points_t.shape[1], dtype=r.dtype, device=R.device)
        for i in range(0, len(r), chunk):
            rows = r[i:i + chunk]
            torch.matmul(rows, points_t, out=products[:len(rows)])
            index[i:i + len(rows)] = products[:len(rows)].argmax(-1)
        return index.reshape(R.shape[:-2])

    def _at_cells(self, per_cell: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
        """(..., N) values per cell of the evaluation grid, (..., 3, 3) rotations -> (...,) the value at each's cell."""
        batch = torch.broadcast_shapes(per_cell.shape[:-1], R.shape[:-2])
        cells = self.nearest_grid_point(R).to(per_cell.device)
        return per_cell.expand(*batch, per_cell.shape[-1]).gather(-1, cells.expand(batch).unsqueeze(-1)).squeeze(-1)

    def _training_log_prob(self, x: torch.Tensor, R: torch.Tensor, s) -> torch.Tensor:
        batch = torch.broadcast_shapes(x.shape[:-1], R.shape[:-2])
        x, R = x.expand(*batch, x.shape[-1]), R.expand(*batch, 3, 3)
        queries = random_rotmat(self.train_queries - 1, dtype=self._dtype, device=x.device)
        target = self.logit(x, R).to(x.dtype).unsqueeze(-1)
        logits = torch.cat([target, self.query_logits(x, queries).to(x.dtype)], -1)
        return (_times(s, logits).log_softmax(-1)[..., 0]) + math.log(self.train_queries)

    def entropy(self, x: torch.Tensor, scale=1.0) -> torch.Tensor:
        """(..., n_params) -> (...,) ``-sum_g p_g log(p_g N)`` over the evaluation grid (uniform 0, >= -log N)."""
        logits = self.grid_logits(x)
        log_p = torch.log_softmax(_times(_checked_scale(scale, logits.dtype, logits.device), logits), -1)
        return -(log_p.exp() * log_p).sum(-1) - math.log(so3_grid_size(self.eval_grid))

    def dispersion(self, x: torch.Tensor, scale=1.0) -> torch.Tensor:
        """(..., n_params) -> (...,) the entropy on the grid: the belief's spread (lower = more certain)."""
        return self.entropy(x, scale)

    def belief_summary(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """(..., n_params) -> ``dispersion`` and ``entropy`` (...,), equal, from one pass over the grid."""
        entropy = self.entropy(x)
        return {"dispersion": entropy, "entropy": entropy}

    def sample(self, x: torch.Tensor, n: int, generator: torch.Generator | None = None, scale=1.0) -> torch.Tensor:
        """(..., n_params) -> (..., n, 3, 3) draws (no gradient): a cell by its mass, then a Haar-uniform point of it.

        The point: by rejection, a Haar-uniform rotation of the geodesic ball of radius
        :func:`~rotlearn.so3.grids.covering_radius_bound` about the cell's grid point (which holds the whole
        Voronoi cell), kept when that grid point is its nearest (about 1 proposal in 4.5 is kept: the ball
        holds N (r - sin r) / pi = 4.4-4.6 cells at every level). ``generator``
        must live on ``x``'s device.
        """
        with torch.no_grad():
            masses = self.cell_masses(x, scale)
            cells = torch.multinomial(masses.reshape(-1, masses.shape[-1]), n, replacement=True, generator=generator)
            R = self._uniform_in_cells(cells.reshape(-1), generator)
        return R.to(x.dtype).reshape(*x.shape[:-1], n, 3, 3)

    def _uniform_in_cells(self, cells: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        """(M,) Voronoi cells of the evaluation grid -> (M, 3, 3) Haar-uniform points of them (float64), by rejection."""
        centres = self.grid(device=cells.device).to(torch.float64)[cells]
        radius = covering_radius_bound(self.eval_grid)
        out = torch.empty_like(centres)
        todo = torch.arange(len(cells), device=cells.device)
        per_round = 8  # proposals per remaining draw and round
        while len(todo):
            offsets = random_rotvec_haar_ball(len(todo) * per_round, radius, generator=generator, device=cells.device)
            proposal = centres[todo].repeat_interleave(per_round, 0) @ rotvec_to_rotmat(offsets)
            kept = (self.nearest_grid_point(proposal) == cells[todo].repeat_interleave(per_round)).reshape(-1, per_round)
            found = kept.any(-1)
            first = kept.to(torch.int8).argmax(-1)
            out[todo[found]] = proposal.reshape(-1, per_round, 3, 3)[found, first[found]]
            todo = todo[~found]
        return out

    def hdr_mass(self, x: torch.Tensor, R: torch.Tensor, n_samples: int = 1024,
                 generator: torch.Generator | None = None, scale=1.0) -> torch.Tensor:
        """(..., n_params), (..., 3, 3) -> (...,) the mass of the cells denser than ``R``'s, plus half the mass of
        those as dense (``R``'s own cell included; the mid-point of the mass that ties leave undecided).

        Exact for the piecewise-constant belief (no sampling: ``n_samples`` and ``generator`` are unused).
        """
        batch = torch.broadcast_shapes(x.shape[:-1], R.shape[:-2])
        if x.shape[:-1] != batch:
            x = x.expand(*batch, x.shape[-1])
        with torch.no_grad():
            masses = self.cell_masses(x, scale)
            logits = self.grid_logits(x)
            at_target = self._at_cells(logits, R).unsqueeze(-1)
            return (masses * (logits > at_target)).sum(-1) + 0.5 * (masses * (logits == at_target)).sum(-1)

    def mode(self, x: torch.Tensor) -> torch.Tensor:
        """(..., n_params) -> (..., 3, 3) the most probable rotation (no gradient; independent of ``scale``).

        The argmax of the logit over the evaluation grid, then ``mode_refine_steps`` steps of gradient
        ascent on the tangent space: ``R <- R Exp(r g / |g|)``, ``g`` the logit's gradient in the rotation
        vector at ``R``, each step kept only if it raises the logit, else ``r`` halved; ``r`` starts at
        half the grid's twist spacing. The result's logit is never below the grid argmax's.
        """
        level = self.eval_grid
        with torch.no_grad():
            cells = self.grid_logits(x, level).argmax(-1)
        with torch.inference_mode(False), torch.enable_grad():
            features = x.detach().clone().to(self._dtype)
            # The rotations in the wider of x's and the scorer's dtypes (scored in the scorer's).
            R = so3_grid_cells(level, cells.clone(), dtype=torch.promote_types(x.dtype, self._dtype))
            best = self.logit(features, R).detach()
            radius = torch.full_like(best, 0.5 * twist_spacing(level))
            for _ in range(self.mode_refine_steps):
                v = torch.zeros(*R.shape[:-2], 3, dtype=R.dtype, device=R.device, requires_grad=True)
                (g,) = torch.autograd.grad(self.logit(features, R @ rotvec_to_rotmat(v)).sum(), v)
                step = g / g.norm(dim=-1, keepdim=True).clamp_min(torch.finfo(g.dtype).tiny) * radius[..., None]
                with torch.no_grad():
                    candidate = R @ rotvec_to_rotmat(step)
                    value = self.logit(features, candidate)
                    better = value > best
                    R = torch.where(better[..., None, None], candidate, R)
                    best = torch.where(better, value, best)
                    radius = torch.where(better, radius, radius / 2)
        return R.detach().to(x.dtype)

    def to_rotmat(self, x: torch.Tensor) -> torch.Tensor:
        """(..., n_params) -> (..., 3, 3) the belief's :meth:`mode`."""
        return self.mode(x)

    def from_rotmat(self, R: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError("rep 'ipdf' has no parameter vector of a given rotation: its parameters are "
                                  "features that a trained scorer reads")

    def mean_log_likelihood_at_scales(self, x: torch.Tensor, R: torch.Tensor) -> Callable[[float], float]:
        """(N, n_params), (N, 3, 3) -> ``scale -> mean log_prob(x, R, scale)`` (float64), for the temperature search
        of ``calibrate=temperature`` (:mod:`rotlearn.calibration`): the grid is scored once, each scale then costs
        a log-sum-exp over the stored (N, 72 * 8^eval_grid) logits (float32)."""
        with torch.no_grad():
            logits = self.query_logits(x, self.grid(device=x.device))
            target = self._at_cells(logits, R).double()
        log_n = math.log(so3_grid_size(self.eval_grid))

        def mean(scale: float) -> float:
            s = _checked_scale(float(scale), torch.float64, x.device)
            log_z = sum(float(torch.logsumexp(s * logits[i:i + 4096].double(), -1).sum()) for i in range(0, len(logits), 4096))
            return s * float(target.mean()) - log_z / len(logits) + log_n

        return mean

    def mean_log_likelihood_by_level(self, x: torch.Tensor, R: torch.Tensor, levels: Sequence[int],
                                     scales: Sequence[float] = (1.0,)) -> dict[int, list[float]]:
        """(N, n_params), (N, 3, 3) -> ``{level: [mean log_prob(x, R, scale) for scale in scales]}`` (float64 means)
        with the evaluation grid of each level in turn: the N -> 8N check of the grid's normalisation error
        (docs/belief.md). Scored in blocks of at most 2^24 (sample, grid point) pairs, each block's grid once for
        every scale; ``eval_grid`` is restored afterwards."""
        bad = [lv for lv in levels if not isinstance(lv, int) or isinstance(lv, bool) or lv < MIN_EVAL_GRID]
        if bad:
            raise ConfigError(f"grid levels must be integers >= {MIN_EVAL_GRID}, got {bad[0]!r}")
        kept, out = self.eval_grid, {}
        try:
            with torch.no_grad():
                for level in levels:
                    self.eval_grid = level
                    rows, totals = max(1, 2 ** 24 // so3_grid_size(level)), [0.0] * len(scales)
                    for i in range(0, len(x), rows):
                        block, targets = x[i:i + rows], R[i:i + rows]
                        for j, scale in enumerate(scales):
                            totals[j] += float(self.log_prob(block, targets, scale=scale).double().sum())
                    out[level] = [total / max(len(x), 1) for total in totals]
        finally:
            self.eval_grid = kept
        return out

    def extra_repr(self) -> str:
        return (f"features={self.n_params}, frequencies={self.frequencies}, train_queries={self.train_queries}, "
                f"eval_grid={self.eval_grid} ({so3_grid_size(self.eval_grid)} points), "
                f"mode_refine_steps={self.mode_refine_steps}")

    def __repr__(self) -> str:
        return nn.Module.__repr__(self)
