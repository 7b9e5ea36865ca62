"""Rotations: the 6D representation, SO(3) exp/log, geodesic angle, wxyz quaternions.

All functions take torch tensors with any leading batch dims (numpy in -> numpy out), float32 or float64, and
are differentiable. Quaternions here are always **wxyz** (w first, as MuJoCo); roma and scipy use xyzw, so the
order is converted explicitly at each call into roma.
"""

from __future__ import annotations

import roma
import torch

from kinefuse.errors import InputError
from kinefuse.geometry._backend import array_io, check_tail

__all__ = [
    "rot6d_to_matrix",
    "matrix_to_rot6d",
    "so3_exp",
    "so3_log",
    "geodesic_angle",
    "quat_wxyz_to_matrix",
    "matrix_to_quat_wxyz",
    "random_rotation",
    "make_generator",
]


def _safe_normalize(
    v: torch.Tensor, fallback: torch.Tensor, scale: torch.Tensor | None = None
) -> torch.Tensor:
    """Normalise `v (...x3)`; where |v| ~ 0 (absolutely, or relative to `scale ...x1`) use unit `fallback`."""
    fi = torch.finfo(v.dtype)
    n = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    tol = torch.full_like(n, fi.tiny**0.5)
    if scale is not None:
        tol = tol + 100.0 * fi.eps * scale
    tiny = n <= tol
    return torch.where(tiny, fallback, v / torch.where(tiny, torch.ones_like(n), n))


def _any_perpendicular(b1: torch.Tensor) -> torch.Tensor:
    """A unit vector perpendicular to unit `b1 (...x3)` (cross with the least-aligned basis axis)."""
    idx = b1.abs().argmin(dim=-1, keepdim=True)
    e = torch.zeros_like(b1).scatter_(-1, idx, 1.0)
    p = torch.linalg.cross(b1, e, dim=-1)
    return p / torch.linalg.vector_norm(p, dim=-1, keepdim=True)


@array_io("x")
def rot6d_to_matrix(x: torch.Tensor) -> torch.Tensor:
    """6D rotation representation to rotation matrix (Zhou et al. 2019, "On the continuity of rotation
    representations in neural networks", CVPR).

    The 6D vector is the first two COLUMNS of R concatenated, `x = [R[..., :, 0], R[..., :, 1]]`; the matrix
    is rebuilt by Gram-Schmidt: b1 = a1/|a1|, b2 = normalised (a2 - (b1.a2) b1), b3 = b1 x b2, R = [b1 b2 b3]
    (columns). Degenerate inputs (a1 ~ 0, or a2 parallel to a1) still return a valid rotation (an arbitrary
    perpendicular completes the frame) instead of NaN.

    Args:
        x: ...x6 tensor.

    Returns:
        ...x3x3 rotation matrices, same dtype as `x`.
    """
    check_tail(x, (6,), "x", "rot6d_to_matrix")
    a1, a2 = x[..., :3], x[..., 3:]
    ex = torch.zeros_like(a1)
    ex[..., 0] = 1.0
    b1 = _safe_normalize(a1, ex)
    r = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    r = r - (b1 * r).sum(-1, keepdim=True) * b1  # second pass: exact orthogonality when a2 is nearly || a1
    scale = torch.linalg.vector_norm(a2, dim=-1, keepdim=True).detach()
    b2 = _safe_normalize(r, _any_perpendicular(b1.detach()), scale)
    b3 = torch.linalg.cross(b1, b2, dim=-1)
    return torch.stack((b1, b2, b3), dim=-1)


@array_io("R")
def matrix_to_rot6d(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrix to the 6D representation of Zhou et al. 2019 (first two columns, concatenated).

    Args:
        R: ...x3x3 rotation matrices.

    Returns:
        ...x6 tensor `[R[..., :, 0], R[..., :, 1]]`.
    """
    check_tail(R, (3, 3), "R", "matrix_to_rot6d")
    return torch.cat((R[..., :, 0], R[..., :, 1]), dim=-1)


@array_io("w")
def so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Rotation vector (axis * angle, rad) to rotation matrix (Rodrigues; roma.rotvec_to_rotmat).

    Args:
        w: ...x3 rotation vectors, rad.

    Returns:
        ...x3x3 rotation matrices.
    """
    check_tail(w, (3,), "w", "so3_exp")
    return roma.rotvec_to_rotmat(w)


@array_io("R")
def so3_log(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrix to rotation vector with norm in [0, pi] (roma.rotmat_to_rotvec).

    Goes through a unit quaternion computed by the largest-diagonal (Shepperd) method, then
    angle = 2 atan2(|v|, w): accurate near 0 and near pi, unlike acos((tr R - 1)/2). At exactly pi the sign
    of the axis is arbitrary.

    Args:
        R: ...x3x3 rotation matrices.

    Returns:
        ...x3 rotation vectors, rad.
    """
    check_tail(R, (3, 3), "R", "so3_log")
    return roma.rotmat_to_rotvec(R)


@array_io("R1", "R2")
def geodesic_angle(R1: torch.Tensor, R2: torch.Tensor) -> torch.Tensor:
    """Geodesic distance on SO(3): the angle of R1^T R2, rad in [0, pi].

    Computed as 2 atan2(|v|, |w|) of the unit quaternion of R1^T R2, which is accurate over the whole range
    (no acos of a clamped trace). Broadcasts leading dims.

    Args:
        R1: ...x3x3 rotation matrices.
        R2: ...x3x3 rotation matrices.

    Returns:
        ... angles, rad, in [0, pi].
    """
    check_tail(R1, (3, 3), "R1", "geodesic_angle")
    check_tail(R2, (3, 3), "R2", "geodesic_angle")
    q = roma.rotmat_to_unitquat(R1.transpose(-1, -2) @ R2)  # xyzw
    v, w = q[..., :3], q[..., 3]
    # sqrt(|v|^2 + tiny) keeps the gradient finite at the identity.
    nv = torch.sqrt((v * v).sum(-1) + torch.finfo(q.dtype).tiny)
    return 2.0 * torch.atan2(nv, w.abs())


@array_io("q_wxyz")
def quat_wxyz_to_matrix(q_wxyz: torch.Tensor) -> torch.Tensor:
    """Quaternion in **wxyz** order (MuJoCo's `xquat`, `body_quat`) to rotation matrix.

    The quaternion is normalised first; a zero quaternion raises `InputError`.

    Args:
        q_wxyz: ...x4 quaternions, w first.

    Returns:
        ...x3x3 rotation matrices.
    """
    check_tail(q_wxyz, (4,), "q_wxyz", "quat_wxyz_to_matrix")
    n = torch.linalg.vector_norm(q_wxyz, dim=-1, keepdim=True)
    if bool((n <= 1e-12).any()) or not bool(torch.isfinite(n).all()):
        raise InputError("quat_wxyz_to_matrix: q_wxyz has a zero-norm or non-finite quaternion")
    q_xyzw = roma.quat_wxyz_to_xyzw(q_wxyz / n)
    return roma.unitquat_to_rotmat(q_xyzw)


@array_io("R")
def matrix_to_quat_wxyz(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrix to unit quaternion in **wxyz** order, canonical sign w >= 0.

    Args:
        R: ...x3x3 rotation matrices.

    Returns:
        ...x4 unit quaternions, w first, w >= 0.
    """
    check_tail(R, (3, 3), "R", "matrix_to_quat_wxyz")
    q_wxyz = roma.quat_xyzw_to_wxyz(roma.rotmat_to_unitquat(R))
    sign = torch.where(q_wxyz[..., :1] < 0, -1.0, 1.0).to(q_wxyz.dtype)
    return q_wxyz * sign


def make_generator(generator: torch.Generator | int | None) -> torch.Generator:
    """A CPU `torch.Generator`: `generator` itself, or a new one seeded with the int (None: random seed)."""
    if isinstance(generator, torch.Generator):
        return generator
    g = torch.Generator()
    if generator is None:
        g.seed()
    elif isinstance(generator, int) and not isinstance(generator, bool):
        g.manual_seed(generator)
    else:
        raise InputError(f"generator must be a torch.Generator, an int seed or None, got {type(generator)}")
    return g


def random_rotation(
    shape: int | tuple[int, ...] = (),
    generator: torch.Generator | int | None = None,
    dtype: torch.dtype = torch.float64,
) -> torch.Tensor:
    """Rotation matrices uniform on SO(3) (Haar measure), from normalised Gaussian quaternions.

    Args:
        shape: leading shape (an int n means (n,)).
        generator: torch.Generator, int seed, or None.
        dtype: output dtype.

    Returns:
        shape x3x3 torch tensor (CPU).
    """
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    if any(s < 0 for s in shape):
        raise InputError(f"random_rotation: shape must be non-negative, got {shape}")
    g = make_generator(generator)
    q = torch.randn((*shape, 4), generator=g, dtype=torch.float64)
    n = torch.linalg.vector_norm(q, dim=-1, keepdim=True)
    q = torch.where(n < 1e-9, torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64), q / n.clamp_min(1e-9))
    return roma.unitquat_to_rotmat(q).to(dtype)
