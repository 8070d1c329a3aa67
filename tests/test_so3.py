"""SO(3) maths against independent oracles (scipy, roma) in float64."""
import math

import numpy as np
import pytest
import roma
import torch
from scipy.spatial.transform import Rotation

from rotlearn import so3

GEN = lambda seed=0: torch.Generator().manual_seed(seed)  # noqa: E731


@pytest.fixture(autouse=True)
def float64_default():
    """Every test here computes in float64; the default is restored for the other test modules."""
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(previous)


def axes(n=50, seed=0):
    return so3.normalize(torch.randn(n, 3, generator=GEN(seed)))


def special_rotvecs():
    """Rotations of exactly 0 and 180 degrees, and near them, about many axes."""
    a = axes(40)
    angles = torch.tensor([0.0, 1e-9, 1e-4, math.pi - 1e-6, math.pi])
    return (a[:, None, :] * angles[None, :, None]).reshape(-1, 3)


def quat_close(q, p, atol=1e-10):
    return bool((so3.quat_distance(q, p) < atol).all())


def test_unitquat_rotmat_matches_scipy_and_roundtrips():
    q = so3.random_unitquat(500, generator=GEN(), dtype=torch.float64)
    R = so3.unitquat_to_rotmat(q)
    ref = torch.from_numpy(Rotation.from_quat(q.numpy()).as_matrix())
    assert torch.allclose(R, ref, atol=1e-12)
    assert quat_close(so3.rotmat_to_unitquat(R), q)
    assert (so3.rotmat_to_unitquat(R)[..., 3] >= 0).all()


def test_rotvec_roundtrip_including_0_and_180_degrees():
    rv = special_rotvecs()
    R = so3.rotvec_to_rotmat(rv)
    ref = torch.from_numpy(Rotation.from_rotvec(rv.numpy()).as_matrix())
    assert torch.allclose(R, ref, atol=1e-12)
    back = so3.rotvec_to_rotmat(so3.rotmat_to_rotvec(R))
    assert torch.allclose(back, R, atol=1e-9)
    angles = torch.linalg.vector_norm(so3.rotmat_to_rotvec(R), dim=-1)
    assert torch.allclose(angles, torch.linalg.vector_norm(rv, dim=-1), atol=1e-7)


def test_sixd_uses_columns_and_roundtrips():
    R = so3.random_rotmat(100, generator=GEN(1), dtype=torch.float64)
    x = so3.rotmat_to_sixd(R)
    assert torch.allclose(x[..., :3], R[..., :, 0]) and torch.allclose(x[..., 3:], R[..., :, 1])
    assert torch.allclose(so3.sixd_to_rotmat(x), R, atol=1e-12)
    assert torch.allclose(so3.sixd_to_rotmat(x * 3.0), R, atol=1e-12)  # scale invariant
    assert torch.allclose(so3.sixd_to_rotmat(x), roma.special_gramschmidt(x.reshape(-1, 2, 3).mT), atol=1e-12)


@pytest.mark.parametrize("convention", ["xyz", "ZYX", "XYZ", "zyx", "zxz", "ZXZ", "yxy", "XZY"])
def test_euler_matches_scipy(convention):
    R = so3.random_rotmat(300, generator=GEN(2), dtype=torch.float64)
    e = so3.rotmat_to_euler(R, convention)
    assert torch.allclose(so3.euler_to_rotmat(e, convention), R, atol=1e-10)
    ref = Rotation.from_euler(convention, e.numpy()).as_matrix()
    assert np.allclose(ref, R.numpy(), atol=1e-10)


@pytest.mark.parametrize("convention", ["ZYX", "xyz", "XYZ", "zxz", "ZXZ", "YXY", "xzy"])
def test_euler_gimbal_lock_roundtrip(convention):
    proper = convention[0].lower() == convention[2].lower()
    middles = [0.0, math.pi] if proper else [math.pi / 2, -math.pi / 2]
    e = torch.tensor([[0.3, m, -0.2] for m in middles])
    R = so3.euler_to_rotmat(e, convention)
    assert torch.allclose(so3.euler_to_rotmat(so3.rotmat_to_euler(R, convention), convention), R, atol=1e-9)


def test_euler_bad_convention_names_it():
    with pytest.raises(ValueError, match="'xxz'"):
        so3.euler_to_rotmat(torch.zeros(3), "xxz")


def test_batch_shapes_are_preserved():
    q = so3.random_unitquat((2, 3, 5), generator=GEN(), dtype=torch.float64)
    R = so3.unitquat_to_rotmat(q)
    assert R.shape == (2, 3, 5, 3, 3)
    assert so3.rotmat_to_unitquat(R).shape == (2, 3, 5, 4)
    assert so3.rotmat_to_rotvec(R).shape == (2, 3, 5, 3)
    assert so3.rotmat_to_euler(R).shape == (2, 3, 5, 3)
    assert so3.angular_distance(R, R).shape == (2, 3, 5)
    one = so3.unitquat_to_rotmat(q[:1, :1, :1])
    assert so3.rotmat_to_unitquat(one).shape == (1, 1, 1, 4)


def test_distances_agree_through_quaternions_matrices_and_rotvecs():
    q = so3.random_unitquat(200, generator=GEN(3), dtype=torch.float64)
    p = so3.random_unitquat(200, generator=GEN(4), dtype=torch.float64)
    R, S = so3.unitquat_to_rotmat(q), so3.unitquat_to_rotmat(p)
    ang = so3.angular_distance(R, S)
    rel = torch.linalg.vector_norm(so3.rotmat_to_rotvec(R @ S.mT), dim=-1)
    assert torch.allclose(ang, rel, atol=1e-9)
    assert torch.allclose(ang, roma.rotmat_geodesic_distance(R, S), atol=1e-9)
    dq = so3.quat_distance(q, p)
    assert torch.allclose(dq, so3.quat_distance(q, -p))
    assert torch.allclose(so3.chordal_distance(R, S) ** 2, 2 * dq**2 * (4 - dq**2), atol=1e-9)  # d_chord^2 = 2 d_quat^2 (4 - d_quat^2)
    assert torch.allclose(ang, 4 * torch.asin(dq / 2), atol=1e-9)


@pytest.mark.parametrize("angle", [0.0, math.pi])
def test_distance_gradients_finite_at_0_and_180_degrees(angle):
    a = axes(20, seed=5)
    R = so3.random_rotmat(20, generator=GEN(6), dtype=torch.float64)
    S = so3.rotvec_to_rotmat(a * angle) @ R
    # |R - S|_F^2 = 2 tr(I - R^T S) = 4 (1 - cos t) = 8 sin^2(t / 2) for rotations t apart.
    expected = {so3.angular_distance: angle, so3.chordal_distance: 2 * math.sqrt(2) * math.sin(angle / 2),
                so3.chordal_distance_sq: 8 * math.sin(angle / 2) ** 2}
    for fn, value in expected.items():
        Rg = R.clone().requires_grad_()
        d = fn(Rg, S)
        assert d.shape == (20,)
        assert torch.allclose(d.detach(), torch.full_like(d, value), atol=1e-6), fn.__name__
        (g,) = torch.autograd.grad(d.sum(), Rg)
        assert torch.isfinite(g).all(), fn.__name__
    q = so3.rotmat_to_unitquat(S).requires_grad_()
    (g,) = torch.autograd.grad(so3.quat_distance(q, so3.rotmat_to_unitquat(S)).sum(), q)
    assert torch.isfinite(g).all()
    rv = (a * angle).requires_grad_()
    (g,) = torch.autograd.grad(so3.rotvec_to_rotmat(rv).sum(), rv)
    assert torch.isfinite(g).all()


def test_random_rotations_are_haar_uniform_chi_square():
    """The rotation angle of a Haar rotation has density (1 - cos t) / pi on [0, pi]."""
    R = so3.random_rotmat(40000, generator=GEN(7), dtype=torch.float64)
    t = so3.angular_distance(R, torch.eye(3).expand_as(R)).numpy()
    edges = np.linspace(0, np.pi, 21)
    cdf = (edges - np.sin(edges)) / np.pi
    expected = np.diff(cdf) * len(t)
    observed, _ = np.histogram(t, edges)
    chi2 = ((observed - expected) ** 2 / expected).sum()
    assert chi2 < 45.3  # 99.9 % quantile of chi-square with 19 dof


def test_bounded_rotations_follow_the_protocol():
    rv = so3.random_rotvec_bounded(20000, 100.0, generator=GEN(8), dtype=torch.float64)
    angle = torch.linalg.vector_norm(rv, dim=-1)
    assert angle.max() < math.radians(100)
    assert abs(angle.mean().item() - math.radians(50)) < 0.01  # uniform angle
    assert so3.normalize(rv).mean(0).abs().max() < 0.03  # isotropic axes
    with pytest.raises(ValueError, match="phi_max"):
        so3.random_rotvec_bounded(3, 0.0)


def test_special_procrustes_gives_rotations_and_matches_roma():
    M = torch.randn(100, 3, 3, generator=GEN(9))
    R = so3.special_procrustes(M)
    assert torch.allclose(R @ R.mT, torch.eye(3).expand_as(R), atol=1e-10)
    assert torch.allclose(torch.det(R), torch.ones(100))
    assert torch.allclose(R, roma.special_procrustes(M), atol=1e-10)


def test_procrustes_symmat_is_the_quadratic_form_and_twice_an_isometry_onto_traceless_matrices():
    """q^T A(M) q = -tr(M^T R(q)) (R from the quaternion, the independent side); A(M) is traceless and
    |A(M)|_F = 2 |M|_F, inner products doubled likewise: why rep=fisher is rep A without the trace and
    with its outputs doubled (docs/results.md, the KITTI demo's belief study)."""
    from rotlearn.so3.procrustes import procrustes_symmat

    M, N = torch.randn(2, 50, 3, 3, generator=GEN(12), dtype=torch.float64)
    q = torch.nn.functional.normalize(torch.randn(50, 4, generator=GEN(13), dtype=torch.float64), dim=-1)
    A = procrustes_symmat(M)
    quad = (q[:, None, :] @ A @ q[:, :, None]).squeeze((-1, -2))
    assert torch.allclose(quad, -(M * so3.unitquat_to_rotmat(q)).sum((-1, -2)), atol=1e-12)
    assert torch.allclose(A.diagonal(dim1=-2, dim2=-1).sum(-1), torch.zeros(50, dtype=torch.float64), atol=1e-12)
    inner = (A * procrustes_symmat(N)).sum((-1, -2))
    assert torch.allclose(inner, 4 * (M * N).sum((-1, -2)), atol=1e-12)


def test_procrustes_qcqp_matches_svd_and_has_finite_gradient_at_rotations():
    from rotlearn.so3.procrustes import special_procrustes_qcqp

    M = torch.randn(200, 3, 3, generator=GEN(10))
    assert torch.allclose(special_procrustes_qcqp(M), so3.special_procrustes(M), atol=1e-9)
    R = so3.random_rotmat(10, generator=GEN(11), dtype=torch.float64).requires_grad_()
    (g,) = torch.autograd.grad(special_procrustes_qcqp(R).sum(), R)
    assert torch.isfinite(g).all()
