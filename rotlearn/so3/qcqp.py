"""The A layer: a differentiable QCQP whose solution is the rotation (NOTES.md section 1).

A network outputs ``theta`` in R^10, mapped to a symmetric 4x4 matrix ``A(theta)`` (upper triangle,
row-major). The rotation is the unit quaternion ``q`` solving ``min q^T A q s.t. q^T q = 1``: the
eigenvector of the smallest eigenvalue ``l1``, with the sign fixed so that ``q_w >= 0``.

Backward is the implicit-function gradient ``dq = -(A - l1 I)^+ dA q``, i.e.
``dL/dA = -sym((A - l1 I)^+ g q^T)`` with ``(A - l1 I)^+ = sum_{k>1} v_k v_k^T / (l_k - l1)``.

Gap guard: the factor ``1 / (l_k - l1)`` is replaced by ``gap / (gap^2 + eps^2)`` with
``eps = gap_eps_rel * ||A||_F + 1e-30`` (``||A||_F = sqrt(sum_k l_k^2)``, between ``max_k |l_k|`` and twice
that, and exact to compute on every solver path). It equals ``1/gap`` to relative error
``(eps/gap)^2`` when the gap is large and is bounded by ``1 / (2 eps)`` as the gap goes to 0, so
forward and backward stay finite when the two smallest eigenvalues (nearly) coincide. There the
minimiser is not unique and any unit vector of the eigenspace is returned.
"""
from __future__ import annotations

import torch

from rotlearn.so3.fast_eig import THETA_FILL, THETA_INDEX, check_finite_symmat, symmat_min_eig_fast, theta_min_eig_fast

_ROWS = torch.tensor([i for i, _ in THETA_INDEX])
_COLS = torch.tensor([j for _, j in THETA_INDEX])
DEFAULT_GAP_EPS_REL = 1e-6


def theta_to_symmat(theta: torch.Tensor) -> torch.Tensor:
    """(..., 10) parameters -> (..., 4, 4) symmetric matrices ``A(theta)`` (upper triangle, row-major)."""
    if theta.shape[-1] != 10:
        raise ValueError(f"theta must have 10 entries in its last dimension, got shape {tuple(theta.shape)}")
    return theta[..., THETA_FILL].unflatten(-1, (4, 4))


def symmat_to_theta(A: torch.Tensor) -> torch.Tensor:
    """(..., 4, 4) symmetric matrices -> (..., 10) their upper triangles, row-major."""
    return A[..., _ROWS.to(A.device), _COLS.to(A.device)]


def unitquat_to_symmat(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternions -> (..., 4, 4) ``I - q q^T``: the smooth global section (Theorem 1)."""
    eye = torch.eye(4, dtype=q.dtype, device=q.device)
    return eye - q[..., :, None] * q[..., None, :]


def implicit_grad_symmat(evals: torch.Tensor, evecs: torch.Tensor, q: torch.Tensor, grad_q: torch.Tensor,
                         gap_eps_rel: float) -> torch.Tensor:
    """Gradient w.r.t. A of a loss with gradient ``grad_q`` w.r.t. the min-eigenvector ``q``.

    Args: evals (..., 4) ascending; evecs (..., 4, 4) columns; q (..., 4) the (sign-fixed) first
    eigenvector; grad_q (..., 4). Returns: (..., 4, 4) symmetric ``-sym((A - l1 I)^+ g q^T)``.
    """
    gaps = evals[..., 1:] - evals[..., :1]
    eps = gap_eps_rel * evals.norm(dim=-1, keepdim=True) + 1e-30  # ||A||_F
    inv_gaps = gaps / (gaps * gaps + eps * eps).clamp_min(torch.finfo(gaps.dtype).tiny)
    others = evecs[..., :, 1:]
    coeffs = (others.mT @ grad_q[..., None]).squeeze(-1) * inv_gaps
    u = (others @ coeffs[..., None]).squeeze(-1)  # (A - l1 I)^+ g
    G = -u[..., :, None] * q[..., None, :]
    return 0.5 * (G + G.mT)


class _MinEigvecEigh(torch.autograd.Function):
    """Min-eigenvector of a symmetric 4x4 matrix through ``torch.linalg.eigh``, analytic backward."""

    @staticmethod
    def forward(ctx, A: torch.Tensor, gap_eps_rel: float):
        evals, evecs = torch.linalg.eigh(A)
        q = evecs[..., 0]
        sign = torch.where(q[..., 3:4] < 0, -1.0, 1.0).to(q.dtype)
        q = q * sign
        ctx.save_for_backward(evals, evecs, q)
        ctx.gap_eps_rel = gap_eps_rel
        return q

    @staticmethod
    def backward(ctx, grad_q: torch.Tensor):
        evals, evecs, q = ctx.saved_tensors
        return implicit_grad_symmat(evals, evecs, q, grad_q, ctx.gap_eps_rel), None


SOLVERS = ("fast", "eigh")


def symmat_min_eigvec(A: torch.Tensor, gap_eps_rel: float = DEFAULT_GAP_EPS_REL, solver: str = "fast") -> torch.Tensor:
    """The QCQP solution. (..., 4, 4) symmetric -> (..., 4) unit quaternion, xyzw, ``q_w >= 0``.

    Differentiable with the analytic implicit-function gradient (gap-guarded, see module docstring).
    ``solver``: ``"fast"`` (``rotlearn.so3.fast_eig``: closed-form 4x4 solver with an exact ``eigh``
    fallback for ill-conditioned samples) or ``"eigh"`` (``torch.linalg.eigh``). Raises
    ``ValueError`` for non-finite input or an unknown solver.
    """
    if A.shape[-2:] != (4, 4):
        raise ValueError(f"A must have shape (..., 4, 4), got {tuple(A.shape)}")
    if solver not in SOLVERS:
        raise ValueError(f"solver={solver!r} is not valid; allowed: {', '.join(SOLVERS)}")
    check_finite_symmat(A)
    if solver == "fast":
        return symmat_min_eig_fast(A, gap_eps_rel)[0]
    return _MinEigvecEigh.apply(A, gap_eps_rel)


def theta_to_unitquat(theta: torch.Tensor, gap_eps_rel: float = DEFAULT_GAP_EPS_REL, solver: str = "fast") -> torch.Tensor:
    """(..., 10) parameters of A -> (..., 4) unit quaternion, xyzw, ``q_w >= 0`` (the A layer).

    With ``solver="fast"`` on the C kernel (CPU) theta goes to the kernel directly, without building A.
    """
    if solver == "fast":
        return theta_min_eig_fast(theta, gap_eps_rel)[0]
    return symmat_min_eigvec(theta_to_symmat(theta), gap_eps_rel, solver)
