"""Conversions between rotation parameterisations.

Conventions (used throughout rotlearn):
- unit quaternions are scalar-last ``(x, y, z, w)``; ``q`` and ``-q`` are the same rotation;
- rotation matrices act on column vectors (``v' = R @ v``);
- rotation vectors are ``angle * axis`` (radians), the matrix logarithm's vee;
- 6D is the first two *columns* of ``R`` concatenated, ``[R[:, 0], R[:, 1]]`` (Zhou et al. 2019);
- Euler angles follow the scipy naming: lowercase axes (``"xyz"``) are extrinsic (fixed frame),
  uppercase (``"XYZ"``) are intrinsic (moving frame), angles in radians.

Every function takes any leading batch shape.
"""
from __future__ import annotations

import torch

_AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


def normalize(x: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Divide the last dimension by its Euclidean norm (floored at ``eps``)."""
    return x / torch.linalg.vector_norm(x, dim=-1, keepdim=True).clamp_min(eps)


def standardize_quat(q: torch.Tensor) -> torch.Tensor:
    """Pick the representative of ``±q`` with ``w >= 0``. Returns: (..., 4) xyzw."""
    return torch.where(q[..., 3:4] < 0, -q, q)


def skew(v: torch.Tensor) -> torch.Tensor:
    """(..., 3) -> (..., 3, 3) cross-product matrix ``[v]_x`` with ``[v]_x u = v x u``."""
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack(
        [torch.stack([o, -z, y], -1), torch.stack([z, o, -x], -1), torch.stack([-y, x, o], -1)], -2
    )


def unitquat_to_rotmat(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternions, xyzw -> (..., 3, 3) rotation matrices."""
    x, y, z, w = q.unbind(-1)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    rows = [
        torch.stack([1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)], -1),
        torch.stack([2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)], -1),
        torch.stack([2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)], -1),
    ]
    return torch.stack(rows, -2)


def quat_to_rotmat(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternions of any non-zero norm, xyzw -> (..., 3, 3) rotation matrices."""
    return unitquat_to_rotmat(normalize(q))


def rotmat_to_unitquat(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions, xyzw, with ``w >= 0``.

    Shepperd's method: of the four algebraically equivalent formulas, each sample uses the one whose
    pivot (4 w^2, 4 x^2, 4 y^2 or 4 z^2) is largest, so no division is by a small number.
    """
    m = R
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    # Candidates, each proportional to q with a positive factor 4 * (pivot component).
    cand_w = torch.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1], 1 + tr], -1)
    cand_x = torch.stack([1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2], m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] - m[..., 1, 2]], -1)
    cand_y = torch.stack([m[..., 0, 1] + m[..., 1, 0], 1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2], m[..., 1, 2] + m[..., 2, 1], m[..., 0, 2] - m[..., 2, 0]], -1)
    cand_z = torch.stack([m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2], m[..., 1, 0] - m[..., 0, 1]], -1)
    cands = torch.stack([cand_x, cand_y, cand_z, cand_w], -2)  # (..., 4, 4)
    pivots = torch.stack([cand_x[..., 0], cand_y[..., 1], cand_z[..., 2], cand_w[..., 3]], -1)
    best = pivots.argmax(-1)
    q = torch.gather(cands, -2, best[..., None, None].expand(*best.shape, 1, 4)).squeeze(-2)
    return standardize_quat(normalize(q))


def rotvec_to_unitquat(rotvec: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors (radians) -> (..., 4) unit quaternions, xyzw (Exp map).

    Uses ``sin(t/2)/t`` with its Taylor series near ``t = 0``, so gradients are finite there.
    """
    theta2 = (rotvec * rotvec).sum(-1, keepdim=True)
    small = theta2 < 1e-6
    theta = torch.sqrt(torch.where(small, torch.ones_like(theta2), theta2))
    half_sinc = torch.where(small, 0.5 - theta2 / 48.0, torch.sin(theta / 2) / theta)
    half_cos = torch.where(small, 1 - theta2 / 8.0, torch.cos(theta / 2))
    return torch.cat([rotvec * half_sinc, half_cos], -1)


def unitquat_to_rotvec(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternions, xyzw -> (..., 3) rotation vectors with angle in [0, pi] (Log map)."""
    q = standardize_quat(q)
    v, w = q[..., :3], q[..., 3:4]
    s2 = (v * v).sum(-1, keepdim=True)
    small = s2 < 1e-12
    s = torch.sqrt(torch.where(small, torch.ones_like(s2), s2))
    angle = 2 * torch.atan2(s, w)
    # angle / sin(angle/2) -> 2 / w * (1 + s^2 / (6 w^2)) for small s (w ~ 1 there).
    factor = torch.where(small, 2 / w.clamp_min(1e-12) * (1 + s2 / 6), angle / s)
    return v * factor


def rotvec_to_rotmat(rotvec: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors (radians) -> (..., 3, 3) rotation matrices (Exp map)."""
    return unitquat_to_rotmat(rotvec_to_unitquat(rotvec))


def rotmat_to_rotvec(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices -> (..., 3) rotation vectors, angle in [0, pi] (Log map)."""
    return unitquat_to_rotvec(rotmat_to_unitquat(R))


def sixd_to_rotmat(x: torch.Tensor) -> torch.Tensor:
    """(..., 6) two 3-vectors ``[a1, a2]`` -> (..., 3, 3) rotation matrices by Gram-Schmidt.

    The columns of the result are ``b1 = a1/|a1|``, ``b2`` = the normalised part of ``a2``
    orthogonal to ``b1``, and ``b3 = b1 x b2`` (Zhou et al. 2019, columns, not rows).
    """
    a1, a2 = x[..., 0:3], x[..., 3:6]
    b1 = normalize(a1)
    b2 = normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1)
    b3 = torch.linalg.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], -1)


def rotmat_to_sixd(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices -> (..., 6) first two columns, ``[R[:, 0], R[:, 1]]``."""
    return torch.cat([R[..., :, 0], R[..., :, 1]], -1)


def special_procrustes(M: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) arbitrary matrices -> (..., 3, 3) the closest rotation in Frobenius norm.

    SVD special orthogonalisation (Levinson et al. 2020): ``U diag(1, 1, det(U V^T)) V^T``.
    """
    U, _, Vh = torch.linalg.svd(M)
    det = torch.det(U @ Vh)
    ones = torch.ones_like(det)
    D = torch.diag_embed(torch.stack([ones, ones, det], -1))
    return U @ D @ Vh


def _check_euler_convention(convention: str) -> tuple[list[int], bool]:
    if (
        len(convention) != 3
        or not (convention.islower() or convention.isupper())
        or any(c not in "xyz" for c in convention.lower())
        or convention[0].lower() == convention[1].lower()
        or convention[1].lower() == convention[2].lower()
    ):
        raise ValueError(
            f"Euler convention {convention!r} is invalid: expected 3 axes from 'xyz', no two adjacent "
            "equal, all lowercase (extrinsic, e.g. 'xyz') or all uppercase (intrinsic, e.g. 'ZYX')"
        )
    return [_AXIS_INDEX[c] for c in convention.lower()], convention.isupper()


def _axis_rotmat(axis: int, angle: torch.Tensor) -> torch.Tensor:
    rotvec = torch.zeros(*angle.shape, 3, dtype=angle.dtype, device=angle.device)
    rotvec[..., axis] = angle
    c, s = torch.cos(angle), torch.sin(angle)
    o, l = torch.zeros_like(angle), torch.ones_like(angle)
    if axis == 0:
        rows = [[l, o, o], [o, c, -s], [o, s, c]]
    elif axis == 1:
        rows = [[c, o, s], [o, l, o], [-s, o, c]]
    else:
        rows = [[c, -s, o], [s, c, o], [o, o, l]]
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


def euler_to_rotmat(angles: torch.Tensor, convention: str = "ZYX") -> torch.Tensor:
    """(..., 3) Euler angles (radians) -> (..., 3, 3) rotation matrices.

    Intrinsic ``"ZYX"`` means ``R = Rz(a0) @ Ry(a1) @ Rx(a2)``; extrinsic ``"xyz"`` means
    ``R = Rz(a2) @ Ry(a1) @ Rx(a0)`` (the two describe the same rotation).
    """
    axes, intrinsic = _check_euler_convention(convention)
    mats = [_axis_rotmat(ax, angles[..., i]) for i, ax in enumerate(axes)]
    if intrinsic:
        return mats[0] @ mats[1] @ mats[2]
    return mats[2] @ mats[1] @ mats[0]


def rotmat_to_euler(R: torch.Tensor, convention: str = "ZYX") -> torch.Tensor:
    """(..., 3, 3) rotation matrices -> (..., 3) Euler angles (radians) for ``convention``.

    Angles: first and third in [-pi, pi); the second in [-pi/2, pi/2] (Tait-Bryan, e.g. ``"ZYX"``)
    or [0, pi] (proper Euler, e.g. ``"ZXZ"``). At gimbal lock, where only a sum or difference of the
    outer angles is defined, one outer angle is set to 0.
    Computed from the quaternion (Bernardes & Viollet 2022), valid for all 12 sequences.
    """
    axes, intrinsic = _check_euler_convention(convention)
    if intrinsic:  # intrinsic ABC equals extrinsic cba with reversed angles
        axes = axes[::-1]
    i, j, k = axes
    proper = i == k
    if proper:
        k = 3 - i - j
    sign = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    q = rotmat_to_unitquat(R)
    qv = [q[..., 0], q[..., 1], q[..., 2]]
    w = q[..., 3]
    if proper:
        a, b, c, d = w, qv[i], qv[j], qv[k] * sign
    else:
        a, b = w - qv[j], qv[i] + qv[k] * sign
        c, d = qv[j] + w, qv[k] * sign - qv[i]
    second = 2 * torch.atan2(torch.hypot(c, d), torch.hypot(a, b))
    half_plus = torch.atan2(b, a)
    half_minus = torch.atan2(d, c)
    eps = 1e-6
    lock0 = second.abs() <= eps
    lock_pi = (second - torch.pi).abs() <= eps
    first = torch.where(lock0, 2 * half_plus, torch.where(lock_pi, -2 * half_minus, half_plus - half_minus))
    third = torch.where(lock0 | lock_pi, torch.zeros_like(second), half_plus + half_minus)
    if not proper:
        third = third * sign
        second = second - torch.pi / 2
    out = torch.stack([first, second, third], -1)
    out = torch.remainder(out + torch.pi, 2 * torch.pi) - torch.pi
    if intrinsic:
        out = out.flip(-1)
    return out
