"""The fast min-eigenvector solver (rotlearn.so3.fast_eig) against float64 eigh."""
from __future__ import annotations

import math

import pytest
import torch

from rotlearn.so3 import fast_eig
from rotlearn.so3.fast_eig import fallback_stats, last_fallback_count, symmat_min_eig_fast
from rotlearn.so3.qcqp import _MinEigvecEigh, symmat_min_eigvec, theta_to_symmat, theta_to_unitquat


def _random_orthogonal(n, gen):
    Q, R = torch.linalg.qr(torch.randn(n, 4, 4, dtype=torch.float64, generator=gen))
    return Q * torch.sign(torch.diagonal(R, dim1=-2, dim2=-1))[:, None, :]


def _from_eig(V, lam):
    return (V * lam[:, None, :]) @ V.mT


def adversarial_batch(n: int, gen: torch.Generator) -> torch.Tensor:
    """(n, 4, 4) float64 symmetric matrices, a mix of random, scaled, shifted, nearly degenerate
    (l1 ~ l2 and l3 ~ l4), exactly degenerate and near-180-degree (q_w ~ 0) cases."""
    k = n // 8
    parts = []
    # 1. Gaussian (GOE-like)
    X = torch.randn(n - 7 * k, 4, 4, dtype=torch.float64, generator=gen)
    parts.append(X + X.mT)
    # 2. scaled by 1e-8 .. 1e8
    X = torch.randn(k, 4, 4, dtype=torch.float64, generator=gen)
    s = 10.0 ** (16 * torch.rand(k, 1, 1, dtype=torch.float64, generator=gen) - 8)
    parts.append((X + X.mT) * s)
    # 3. shifted: c I + X, |c| up to 1e3 |X|
    X = torch.randn(k, 4, 4, dtype=torch.float64, generator=gen)
    c = 10.0 ** (3 * torch.rand(k, 1, 1, dtype=torch.float64, generator=gen)) * torch.sign(torch.randn(k, 1, 1, dtype=torch.float64, generator=gen))
    parts.append(X + X.mT + c * torch.eye(4, dtype=torch.float64))
    # 4. nearly degenerate l1 ~ l2: relative gaps 1e-14 .. 1e-1
    lam = torch.sort(torch.randn(k, 4, dtype=torch.float64, generator=gen), -1).values
    lam[:, 1] = lam[:, 0] + 10.0 ** (13 * torch.rand(k, dtype=torch.float64, generator=gen) - 14) * (lam[:, 3] - lam[:, 0] + 1)
    lam[:, 2:] = torch.maximum(lam[:, 2:], lam[:, 1:2])
    parts.append(_from_eig(_random_orthogonal(k, gen), lam))
    # 5. nearly degenerate l3 ~ l4 (l1 well separated)
    lam = torch.sort(torch.randn(k, 4, dtype=torch.float64, generator=gen), -1).values
    lam[:, 3] = lam[:, 2] + 10.0 ** (-10 * torch.rand(k, dtype=torch.float64, generator=gen))
    parts.append(_from_eig(_random_orthogonal(k, gen), lam))
    # 6. the smooth section I - q q^T plus noise, with q_w ~ 0 (near 180 degrees)
    q = torch.randn(k, 4, dtype=torch.float64, generator=gen)
    q[:, 3] = 10.0 ** (-12 * torch.rand(k, dtype=torch.float64, generator=gen)) * torch.sign(torch.randn(k, dtype=torch.float64, generator=gen))
    q[: k // 4, 3] = 0.0
    q = q / q.norm(dim=-1, keepdim=True)
    X = torch.randn(k, 4, 4, dtype=torch.float64, generator=gen) * 10.0 ** (-6 * torch.rand(k, 1, 1, dtype=torch.float64, generator=gen))
    parts.append(torch.eye(4, dtype=torch.float64) - q[:, :, None] * q[:, None, :] + 0.1 * (X + X.mT))
    # 7. exactly degenerate: multiples of I, zero, repeated smallest eigenvalue (and I - 2 e e^T: simple)
    m = k
    lam = torch.sort(torch.randn(m, 4, dtype=torch.float64, generator=gen), -1).values
    lam[:, 1] = lam[:, 0]
    D = _from_eig(_random_orthogonal(m, gen), lam)
    D[0::5] = torch.eye(4, dtype=torch.float64) * torch.randn(len(D[0::5]), 1, 1, dtype=torch.float64, generator=gen)
    D[1::5] = 0.0
    e = torch.randn(len(D[2::5]), 4, dtype=torch.float64, generator=gen)
    e = e / e.norm(dim=-1, keepdim=True)
    D[2::5] = torch.eye(4, dtype=torch.float64) - 2 * e[:, :, None] * e[:, None, :]
    parts.append(D)
    # 8. eigenvalues of wildly different magnitudes
    lam = torch.sort(torch.randn(k, 4, dtype=torch.float64, generator=gen) * 10.0 ** (8 * torch.rand(k, 4, dtype=torch.float64, generator=gen) - 4), -1).values
    parts.append(_from_eig(_random_orthogonal(k, gen), lam))
    A = torch.cat(parts)
    A = 0.5 * (A + A.mT)
    return A[torch.randperm(n, generator=gen)]


def check_against_eigh(A: torch.Tensor, q: torch.Tensor, l1: torch.Tensor, tol: float):
    """q from the fast solver on A (any dtype) vs float64 eigh of the same (exactly upcast) matrices.

    Where eigh's own answer is well defined (relative gap > 1e-9) q must agree with it up to sign
    (and exactly in sign where |q_w| is not tiny); elsewhere q must lie in the eigenspace of the
    eigenvalues within 1e-9 relative of l1. Returns the max error (radians, on S^3).
    """
    A64 = A.double()
    evals, evecs = torch.linalg.eigh(A64)
    q = q.double()
    assert torch.isfinite(q).all() and torch.isfinite(l1).all()
    assert torch.allclose(q.norm(dim=-1), torch.ones(len(q), dtype=torch.float64), atol=10 * tol)
    assert (q[:, 3] >= 0).all()
    scale = evals.abs().amax(-1).clamp_min(1e-300)
    near = (evals - evals[:, :1]) <= 1e-9 * scale[:, None]  # eigenvalues clustered with l1
    # sin of the angle between q and the cluster: the part of q outside it
    err = ((evecs.mT @ q[:, :, None]).squeeze(-1) * ~near).norm(dim=-1) / q.norm(dim=-1)
    assert err.max() <= tol, (err.max(), err.argmax())
    simple = near.sum(-1) == 1
    q0 = evecs[:, :, 0] * torch.where(evecs[:, 3:4, 0] < 0, -1.0, 1.0)
    chord = torch.minimum((q - q0).norm(dim=-1), (q + q0).norm(dim=-1))
    assert chord[simple].max() <= tol
    signed = simple & (q0[:, 3] > 1e-3)
    assert ((q - q0).norm(dim=-1)[signed]).max() <= tol  # the q_w >= 0 convention, no sign flips
    assert ((l1.double() - evals[:, 0]).abs() / scale).max() <= 10 * tol
    return max(err.max().item(), chord[simple].max().item())


def eigh_reference_grad(A: torch.Tensor, gq: torch.Tensor, gl: torch.Tensor, gap_eps_rel: float) -> torch.Tensor:
    """The eigh path's analytic gradient of ``<q, gq> + l1 gl`` wrt A, float64."""
    A64 = A.detach().double().requires_grad_()
    q0 = _MinEigvecEigh.apply(A64, gap_eps_rel)
    l0 = torch.linalg.eigvalsh(A64)[:, 0]
    (g,) = torch.autograd.grad((q0 * gq.double()).sum() + (l0 * gl.double()).sum(), A64)
    return g


def fast_grad(A, gq, gl, gap_eps_rel=1e-6):
    A = A.detach().clone().requires_grad_()
    q, l1 = symmat_min_eig_fast(A, gap_eps_rel, min_batch=0)
    (g,) = torch.autograd.grad((q * gq).sum() + (l1 * gl).sum(), A)
    return q, l1, g


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-5), (torch.float32, 1e-4)])
def test_random_batches_match_eigh(dtype, tol):
    gen = torch.Generator().manual_seed(0)
    theta = torch.randn(20000, 10, dtype=torch.float64, generator=gen).to(dtype)
    A = theta_to_symmat(theta)
    q, l1 = symmat_min_eig_fast(A, min_batch=0)
    check_against_eigh(A, q, l1, tol)
    assert last_fallback_count() < 0.005 * len(A)  # rare on random inputs


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-5), (torch.float32, 1e-4)])
def test_adversarial_batches_match_eigh(dtype, tol):
    gen = torch.Generator().manual_seed(1)
    A = adversarial_batch(40000, gen).to(dtype)
    q, l1 = symmat_min_eig_fast(A, min_batch=0)
    err = check_against_eigh(A, q, l1, tol)
    assert err <= tol
    assert last_fallback_count() > 0


def test_exactly_degenerate_fall_back_and_are_counted():
    gen = torch.Generator().manual_seed(2)
    X = torch.randn(1000, 4, 4, dtype=torch.float64, generator=gen)
    good = X + X.mT
    V = _random_orthogonal(6, gen)
    bad = torch.stack([
        torch.eye(4, dtype=torch.float64),
        torch.zeros(4, 4, dtype=torch.float64),
        -3.0 * torch.eye(4, dtype=torch.float64),
        _from_eig(V[3:4], torch.tensor([[1.0, 1.0, 2.0, 3.0]], dtype=torch.float64))[0],
        _from_eig(V[4:5], torch.tensor([[-2.0, -2.0, -2.0, 5.0]], dtype=torch.float64))[0],
        _from_eig(V[5:6], torch.tensor([[0.0, 1e-13, 1.0, 2.0]], dtype=torch.float64))[0],
    ])
    A = torch.cat([good, bad])
    before = fallback_stats()
    for dtype in (torch.float64, torch.float32):
        Ad = A.to(dtype).detach().clone().requires_grad_()
        q, l1 = symmat_min_eig_fast(Ad, min_batch=0)
        n = last_fallback_count()
        assert len(bad) <= n < len(bad) + 10
        (q.sum() + l1.sum()).backward()
        assert torch.isfinite(q).all() and torch.isfinite(l1).all() and torch.isfinite(Ad.grad).all()
        # any unit vector of the repeated eigenspace is a valid answer: check the residual
        r = (A.double() @ q.double()[:, :, None]).squeeze(-1) - l1.double()[:, None] * q.double()
        assert (r.norm(dim=-1) <= 1e-5 * (1 + A.double().abs().amax((-2, -1)))).all()
    after = fallback_stats()
    assert after["fallbacks"] - before["fallbacks"] >= 2 * len(bad)
    assert after["calls"] - before["calls"] == 2


def test_identity_minus_reflection_is_fast_and_exact():
    """I - 2 e e^T has the simple smallest eigenvalue -1 with eigenvector e: no fallback needed."""
    gen = torch.Generator().manual_seed(3)
    e = torch.randn(2000, 4, dtype=torch.float64, generator=gen)
    e = e / e.norm(dim=-1, keepdim=True)
    A = torch.eye(4, dtype=torch.float64) - 2 * e[:, :, None] * e[:, None, :]
    q, l1 = symmat_min_eig_fast(A, min_batch=0)
    assert last_fallback_count() == 0
    e = e * torch.where(e[:, 3:] < 0, -1.0, 1.0)
    assert (q - e).abs().max() < 1e-12
    assert (l1 + 1).abs().max() < 1e-12


def test_near_180_degrees_sign_convention():
    gen = torch.Generator().manual_seed(4)
    q = torch.randn(3000, 4, dtype=torch.float64, generator=gen)
    q[:1000, 3] = 0.0
    q[1000:2000, 3] = 1e-9
    q[2000:, 3] = -1e-5
    q = q / q.norm(dim=-1, keepdim=True)
    A = torch.eye(4, dtype=torch.float64) - q[:, :, None] * q[:, None, :]
    out, _ = symmat_min_eig_fast(A, min_batch=0)
    assert (out[:, 3] >= 0).all()
    chord = torch.minimum((out - q).norm(dim=-1), (out + q).norm(dim=-1))
    assert chord.max() < 1e-10
    # where q_w is resolvable the sign follows it
    assert ((out[2000:] + q[2000:]).norm(dim=-1)).max() < 1e-10


@pytest.mark.parametrize("gap_eps_rel", [1e-6, 1e-3, 1e-1])
def test_gradients_match_eigh_path_float64(gap_eps_rel):
    gen = torch.Generator().manual_seed(5)
    A = adversarial_batch(8000, gen)
    gq = torch.randn(len(A), 4, dtype=torch.float64, generator=gen)
    gl = torch.randn(len(A), dtype=torch.float64, generator=gen)
    q, l1, g = fast_grad(A, gq, gl, gap_eps_rel)
    q0 = _MinEigvecEigh.apply(A, gap_eps_rel)
    # compare only where q is unique (sign included): elsewhere the gradient of an arbitrary
    # eigenspace member is not comparable
    evals = torch.linalg.eigvalsh(A)
    scale = evals.abs().amax(-1).clamp_min(1e-300)
    unique = ((evals[:, 1] - evals[:, 0]) > 1e-6 * scale) & (q0[:, 3] > 1e-6)
    g0 = eigh_reference_grad(A, gq, gl, gap_eps_rel)
    assert torch.isfinite(g).all()
    rel = (g - g0).norm(dim=(-2, -1)) / g0.norm(dim=(-2, -1)).clamp_min(1e-300)
    assert rel[unique].max() < 1e-6, rel[unique].max()
    assert unique.float().mean() > 0.7


def test_gradients_float32_close():
    gen = torch.Generator().manual_seed(6)
    theta = torch.randn(20000, 10, generator=gen)
    A = theta_to_symmat(theta)
    gq = torch.randn(len(A), 4, generator=gen)
    gl = torch.randn(len(A), generator=gen)
    _, _, g = fast_grad(A, gq, gl)
    g0 = eigh_reference_grad(A, gq, gl, 1e-6)
    rel = (g.double() - g0).norm(dim=(-2, -1)) / g0.norm(dim=(-2, -1))
    assert torch.isfinite(g).all()
    assert rel.max() < 1e-3 and rel.median() < 1e-6


def test_gradcheck_float64():
    gen = torch.Generator().manual_seed(7)
    theta = torch.randn(6, 10, dtype=torch.float64, generator=gen)
    theta[0] = torch.tensor([1.0, 0, 0, 0, 1, 0, 0, 1, 0, 1], dtype=torch.float64)  # I ...
    theta[0] += 0.3 * torch.randn(10, dtype=torch.float64, generator=gen)  # ... plus a perturbation
    theta.requires_grad_()

    def f(th):
        q, l1 = symmat_min_eig_fast(theta_to_symmat(th), min_batch=0)
        return q, l1

    assert torch.autograd.gradcheck(f, (theta,), eps=1e-6, atol=1e-6, rtol=1e-5)
    assert last_fallback_count() == 0
    # the A layer entry point, with the default solver
    assert torch.autograd.gradcheck(lambda th: theta_to_unitquat(th, solver="fast"), (theta,), eps=1e-6, atol=1e-6)


def test_small_batches_take_eigh_and_match():
    gen = torch.Generator().manual_seed(8)
    theta = torch.randn(100, 10, dtype=torch.float64, generator=gen, requires_grad=True)
    before = fallback_stats()["small_batch_calls"]
    q = theta_to_unitquat(theta)  # solver="fast" by default; B = 100 < SMALL_BATCH on CPU
    assert fallback_stats()["small_batch_calls"] == before + 1
    q_fast, _ = symmat_min_eig_fast(theta_to_symmat(theta), min_batch=0)
    assert (q - q_fast).abs().max() < 1e-8
    q.sum().backward()
    assert torch.isfinite(theta.grad).all()


def test_solver_argument_and_batch_shapes():
    gen = torch.Generator().manual_seed(9)
    theta = torch.randn(3, 700, 10, generator=gen)
    qe = theta_to_unitquat(theta, solver="eigh")
    qf = theta_to_unitquat(theta, solver="fast")
    assert qf.shape == (3, 700, 4)
    assert torch.minimum((qe - qf).norm(dim=-1), (qe + qf).norm(dim=-1)).max() < 1e-4
    with pytest.raises(ValueError, match="solver"):
        theta_to_unitquat(theta, solver="qr")
    A = theta_to_symmat(theta)
    A[1, 3, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="not finite"):
        symmat_min_eigvec(A)
    q, l1 = symmat_min_eig_fast(torch.zeros(0, 4, 4))
    assert q.shape == (0, 4) and l1.shape == (0,)


def test_representation_uses_the_solver():
    from rotlearn.representations import build_representation

    rep = build_representation("A")
    assert rep.solver == "fast"
    x = torch.randn(600, 10, generator=torch.Generator().manual_seed(10))
    q1 = rep.to_unitquat(x)
    q2 = build_representation("A", solver="eigh").to_unitquat(x)
    assert torch.minimum((q1 - q2).norm(dim=-1), (q1 + q2).norm(dim=-1)).max() < 1e-4


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    gen = torch.Generator().manual_seed(11)
    A = adversarial_batch(20000, gen)
    for dtype, tol in ((torch.float64, 1e-5), (torch.float32, 1e-4)):
        Ad = A.to(dtype).cuda().requires_grad_()
        q, l1 = symmat_min_eig_fast(Ad)
        check_against_eigh(A.to(dtype), q.cpu(), l1.cpu(), tol)
        (q.sum() + l1.sum()).backward()
        assert torch.isfinite(Ad.grad).all()


@pytest.mark.slow
def test_one_million_mixed_inputs():
    """1e6 mixed adversarial matrices: float32 and float64 accuracy, float64 and float32 gradients."""
    gen = torch.Generator().manual_seed(12)
    n_fb = {torch.float32: 0, torch.float64: 0}
    worst = {torch.float32: 0.0, torch.float64: 0.0}
    worst_grad = {torch.float32: 0.0, torch.float64: 0.0}
    chunk = 100_000
    for _ in range(10):
        A = adversarial_batch(chunk, gen)
        gq = torch.randn(chunk, 4, dtype=torch.float64, generator=gen)
        gl = torch.randn(chunk, dtype=torch.float64, generator=gen)
        evals = torch.linalg.eigvalsh(A)
        scale = evals.abs().amax(-1).clamp_min(1e-300)
        for dtype, tol in ((torch.float64, 1e-5), (torch.float32, 1e-4)):
            Ad = A.to(dtype)
            q, l1, g = fast_grad(Ad, gq.to(dtype), gl.to(dtype))
            n_fb[dtype] += last_fallback_count()
            worst[dtype] = max(worst[dtype], check_against_eigh(Ad, q, l1, tol))
            assert torch.isfinite(g).all()
            q0 = _MinEigvecEigh.apply(Ad.double(), 1e-6)
            ev = torch.linalg.eigvalsh(Ad.double())
            unique = ((ev[:, 1] - ev[:, 0]) > 1e-2 * scale) & (q0[:, 3] > 1e-3)
            g0 = eigh_reference_grad(Ad, gq, gl, 1e-6)
            rel = ((g.double() - g0).norm(dim=(-2, -1)) / g0.norm(dim=(-2, -1)).clamp_min(1e-300))[unique]
            worst_grad[dtype] = max(worst_grad[dtype], rel.max().item())
    assert worst_grad[torch.float64] < 1e-6
    assert worst_grad[torch.float32] < 1e-2
    # report: python -m pytest -m slow -s tests/test_fast_eig.py
    print(f"\n1e6 mixed: max err f64 {worst[torch.float64]:.2e} f32 {worst[torch.float32]:.2e}; "
          f"grad rel err f64 {worst_grad[torch.float64]:.2e} f32 {worst_grad[torch.float32]:.2e}; "
          f"fallbacks f64 {n_fb[torch.float64]} f32 {n_fb[torch.float32]}")
