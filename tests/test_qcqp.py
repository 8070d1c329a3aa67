"""The A layer and Bingham quantities."""
import pytest
import torch

from rotlearn import so3

GEN = lambda seed=0: torch.Generator().manual_seed(seed)  # noqa: E731


def eigh_reference(theta):
    """Plain autograd through torch.linalg.eigh: the oracle of the custom layer."""
    _, v = torch.linalg.eigh(so3.theta_to_symmat(theta))
    return so3.standardize_quat(v[..., 0])


def test_theta_symmat_roundtrip_and_layout():
    theta = torch.arange(1.0, 11.0)
    A = so3.theta_to_symmat(theta)
    assert torch.equal(A, A.mT)
    assert A[0].tolist() == [1, 2, 3, 4] and A[1, 1:].tolist() == [5, 6, 7] and A[3, 3] == 10
    assert torch.equal(so3.symmat_to_theta(A), theta)
    with pytest.raises(ValueError, match="10 entries"):
        so3.theta_to_symmat(torch.zeros(9))


@pytest.mark.parametrize("solver", ["eigh", "fast"])
def test_min_eigvec_is_the_qcqp_solution(solver):
    theta = torch.randn(256, 10, generator=GEN(), dtype=torch.float64)
    q = so3.symmat_min_eigvec(so3.theta_to_symmat(theta), solver=solver)
    assert torch.allclose(torch.linalg.vector_norm(q, dim=-1), torch.ones(256, dtype=torch.float64))
    assert (q[..., 3] >= 0).all()
    assert (so3.quat_distance(q, eigh_reference(theta)) < 1e-9).all()


def test_section_recovers_the_rotation():
    """g(q) = I - q q^T has min-eigenvector ±q (Theorem 1)."""
    q = so3.random_unitquat(100, generator=GEN(1), dtype=torch.float64)
    back = so3.symmat_min_eigvec(so3.unitquat_to_symmat(q))
    assert (so3.quat_distance(back, q) < 1e-10).all()


def test_gradcheck_against_definition():
    theta = torch.randn(6, 10, generator=GEN(2), dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(so3.theta_to_unitquat, (theta,))


def test_gradient_matches_autograd_through_eigh():
    theta = torch.randn(64, 10, generator=GEN(3), dtype=torch.float64, requires_grad=True)
    w = torch.randn(64, 4, generator=GEN(4), dtype=torch.float64)
    (g_layer,) = torch.autograd.grad((so3.theta_to_unitquat(theta) * w).sum(), theta)
    (g_ref,) = torch.autograd.grad((eigh_reference(theta) * w).sum(), theta)
    assert torch.allclose(g_layer, g_ref, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_degenerate_A_stays_finite(dtype):
    """Repeated smallest eigenvalue: eigh's own gradient is infinite here; the layer's is finite."""
    eye = torch.eye(4, dtype=dtype)
    e = so3.normalize(torch.randn(4, generator=GEN(5), dtype=dtype))
    near = torch.diag(torch.tensor([1.0, 1.0 + 1e-7, 2.0, 3.0], dtype=dtype))
    mats = torch.stack([eye, torch.zeros(4, 4, dtype=dtype), eye - torch.outer(e, e), near, -eye * 1e6, eye * 1e-12])
    A = mats.clone().requires_grad_()
    q = so3.symmat_min_eigvec(A)
    loss = (q * torch.randn(q.shape, generator=GEN(6), dtype=dtype)).sum()
    (g,) = torch.autograd.grad(loss, A)
    assert torch.isfinite(q).all() and torch.isfinite(g).all()
    assert torch.allclose(torch.linalg.vector_norm(q, dim=-1), torch.ones(len(q), dtype=dtype), atol=1e-5)


def test_non_finite_input_is_a_clear_error():
    A = torch.eye(4).repeat(3, 1, 1)
    A[1, 2, 2] = float("nan")
    with pytest.raises(ValueError, match="not finite.*index \\(1,\\)"):
        so3.symmat_min_eigvec(A)


def test_bingham_quantities():
    q = so3.random_unitquat(10, generator=GEN(7), dtype=torch.float64)
    lam_true = torch.tensor([-30.0, -20.0, -5.0], dtype=torch.float64)
    # Build A with known eigenvalues: l1 = 1, others 1 - lam (descending dispersion order).
    D, _ = torch.linalg.qr(torch.randn(10, 4, 4, generator=GEN(8), dtype=torch.float64))
    evals = torch.tensor([1.0, 6.0, 21.0, 31.0], dtype=torch.float64)
    A = D @ torch.diag(evals) @ D.mT
    assert torch.allclose(so3.symmat_eigvals(A), evals.expand(10, 4))
    disp = so3.dispersion_coefficients(so3.symmat_eigvals(A))
    assert torch.allclose(disp, lam_true.expand(10, 3))
    assert torch.allclose(so3.dispersion_trace(so3.symmat_eigvals(A)), lam_true.sum().expand(10))
    Dm, lam = so3.bingham_params(A)
    assert torch.allclose(Dm @ torch.diag_embed(lam) @ Dm.mT, -A + torch.eye(4, dtype=torch.float64), atol=1e-10)
    assert torch.allclose(lam[..., 3], torch.zeros(10, dtype=torch.float64))
    mode = so3.symmat_min_eigvec(A)
    assert (so3.quat_distance(so3.standardize_quat(Dm[..., 3]), mode) < 1e-10).all()
    del q
