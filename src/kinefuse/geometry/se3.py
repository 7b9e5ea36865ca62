"""Rigid transforms T_a_b (4x4, frame b expressed in frame a) and the egocentric pose update.

Batched torch on any leading dims (numpy in -> numpy out), float32/float64, differentiable. The egocentric
update is FoundationPose's (Wen et al. 2024) and the paper's: t' = t + dt, R' = dR @ R, with dt and dR in
camera-frame axes and the rotation about the object centre (not about the camera origin).
"""

from __future__ import annotations

import math

import torch

from kinefuse.errors import InputError
from kinefuse.geometry._backend import array_io, check_tail
from kinefuse.geometry.rotations import make_generator, so3_exp

__all__ = [
    "make_T",
    "se3_inverse",
    "se3_compose",
    "transform_points",
    "egocentric_update",
    "egocentric_delta",
    "perturb_pose",
    "is_valid_se3",
]


@array_io("R", "t")
def make_T(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Homogeneous transform from rotation and translation (leading dims broadcast).

    Args:
        R: ...x3x3 rotation.
        t: ...x3 translation, m.

    Returns:
        ...x4x4 `[[R, t], [0, 0, 0, 1]]`.
    """
    check_tail(R, (3, 3), "R", "make_T")
    check_tail(t, (3,), "t", "make_T")
    try:
        batch = torch.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    except RuntimeError as exc:
        raise InputError(f"make_T: leading dims of R {tuple(R.shape)} and t {tuple(t.shape)} differ") from exc
    top = torch.cat((R.expand(*batch, 3, 3), t.expand(*batch, 3)[..., None]), dim=-1)
    bottom = torch.zeros((*batch, 1, 4), dtype=R.dtype, device=R.device)
    bottom[..., 0, 3] = 1.0
    return torch.cat((top, bottom), dim=-2)


@array_io("T")
def se3_inverse(T: torch.Tensor) -> torch.Tensor:
    """Inverse of a rigid transform, `T_b_a` from `T_a_b`, using R^T (not a general matrix inverse).

    Args:
        T: ...x4x4 rigid transforms.

    Returns:
        ...x4x4 `[[R^T, -R^T t], [0, 1]]`.
    """
    check_tail(T, (4, 4), "T", "se3_inverse")
    Rt = T[..., :3, :3].transpose(-1, -2)
    return make_T(Rt, -(Rt @ T[..., :3, 3:])[..., 0])


@array_io("A", "B")
def se3_compose(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """Composition `A @ B` (e.g. `T_a_c = se3_compose(T_a_b, T_b_c)`); leading dims broadcast.

    Args:
        A: ...x4x4.
        B: ...x4x4.

    Returns:
        ...x4x4.
    """
    check_tail(A, (4, 4), "A", "se3_compose")
    check_tail(B, (4, 4), "B", "se3_compose")
    return A @ B


@array_io("T", "p")
def transform_points(T: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """Map points from frame b to frame a with `T_a_b`: `p_a = R p_b + t`.

    Args:
        T: ...x4x4 transforms `T_a_b`.
        p: ...xNx3 points in frame b (leading dims broadcast with T's).

    Returns:
        ...xNx3 points in frame a.
    """
    check_tail(T, (4, 4), "T", "transform_points")
    check_tail(p, (3,), "p", "transform_points")
    if p.dim() < 2:
        raise InputError(f"transform_points: p must have shape ...xNx3, got {tuple(p.shape)}")
    return p @ T[..., :3, :3].transpose(-1, -2) + T[..., None, :3, 3]


@array_io("T", "dt", "dR")
def egocentric_update(T: torch.Tensor, dt: torch.Tensor, dR: torch.Tensor) -> torch.Tensor:
    """Apply an egocentric update to `T_cam_obj`: t' = t + dt, R' = dR @ R (FoundationPose's).

    dt and dR are in camera-frame axes; the rotation is about the object centre, so it does not move t.

    Args:
        T: ...x4x4 poses `T_cam_obj`.
        dt: ...x3 translation update, m, camera axes.
        dR: ...x3x3 rotation update, camera axes.

    Returns:
        ...x4x4 updated poses.
    """
    check_tail(T, (4, 4), "T", "egocentric_update")
    check_tail(dt, (3,), "dt", "egocentric_update")
    check_tail(dR, (3, 3), "dR", "egocentric_update")
    return make_T(dR @ T[..., :3, :3], T[..., :3, 3] + dt)


@array_io("T_from", "T_to")
def egocentric_delta(T_from: torch.Tensor, T_to: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The egocentric update taking `T_from` to `T_to`: dt = t_to - t_from, dR = R_to R_from^T.

    `egocentric_update(T_from, *egocentric_delta(T_from, T_to)) == T_to`; this is the refiner's target.

    Args:
        T_from: ...x4x4 poses.
        T_to: ...x4x4 poses.

    Returns:
        (dt ...x3 in m, dR ...x3x3), camera-frame axes.
    """
    check_tail(T_from, (4, 4), "T_from", "egocentric_delta")
    check_tail(T_to, (4, 4), "T_to", "egocentric_delta")
    dt = T_to[..., :3, 3] - T_from[..., :3, 3]
    dR = T_to[..., :3, :3] @ T_from[..., :3, :3].transpose(-1, -2)
    return dt, dR


def _check_range(rng: tuple[float, float], name: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in rng)
    except (TypeError, ValueError) as exc:
        raise InputError(f"perturb_pose: {name} must be a pair (low, high), got {rng!r}") from exc
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0 or hi < lo:
        raise InputError(f"perturb_pose: {name} must satisfy 0 <= low <= high, got {rng!r}")
    return lo, hi


def _unit_vectors(shape: tuple[int, ...], g: torch.Generator) -> torch.Tensor:
    v = torch.randn((*shape, 3), generator=g, dtype=torch.float64)
    n = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    return torch.where(n < 1e-9, torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64), v / n.clamp_min(1e-9))


@array_io("T")
def perturb_pose(
    T: torch.Tensor,
    rot_deg_range: tuple[float, float] = (1.0, 10.0),
    trans_m_range: tuple[float, float] = (0.002, 0.010),
    generator: torch.Generator | int | None = None,
) -> torch.Tensor:
    """Random egocentric perturbation of poses, as used for refiner training pairs.

    For each pose: the rotation angle is uniform in `rot_deg_range` about a uniformly random axis, the
    translation norm is uniform in `trans_m_range` along a uniformly random direction; both are applied with
    `egocentric_update` (camera axes, about the object centre). Sampling is in float64 on CPU, then cast.

    Args:
        T: ...x4x4 poses `T_cam_obj`.
        rot_deg_range: (low, high) rotation angle, degrees.
        trans_m_range: (low, high) translation norm, m.
        generator: torch.Generator, int seed, or None.

    Returns:
        ...x4x4 perturbed poses (use `egocentric_delta` to recover the applied (dt, dR)).
    """
    check_tail(T, (4, 4), "T", "perturb_pose")
    rlo, rhi = _check_range(rot_deg_range, "rot_deg_range")
    tlo, thi = _check_range(trans_m_range, "trans_m_range")
    g = make_generator(generator)
    batch = tuple(T.shape[:-2])
    axis = _unit_vectors(batch, g)
    angle = torch.deg2rad(rlo + (rhi - rlo) * torch.rand(batch, generator=g, dtype=torch.float64))
    direction = _unit_vectors(batch, g)
    norm = tlo + (thi - tlo) * torch.rand(batch, generator=g, dtype=torch.float64)
    dR = so3_exp(axis * angle[..., None]).to(device=T.device, dtype=T.dtype)
    dt = (direction * norm[..., None]).to(device=T.device, dtype=T.dtype)
    return egocentric_update(T, dt, dR)


@array_io("T")
def is_valid_se3(T: torch.Tensor, atol: float = 1e-6) -> torch.Tensor:
    """Whether each 4x4 is a rigid transform: finite, bottom row [0, 0, 0, 1], R^T R = I and det R = +1.

    Args:
        T: ...x4x4.
        atol: absolute tolerance on each check.

    Returns:
        ... bool (a 0-d bool for a single 4x4).
    """
    check_tail(T, (4, 4), "T", "is_valid_se3")
    finite = torch.isfinite(T).flatten(-2).all(-1)
    Tf = torch.nan_to_num(T)
    bottom = torch.zeros(4, dtype=T.dtype, device=T.device)
    bottom[3] = 1.0
    ok_bottom = ((Tf[..., 3, :] - bottom).abs() <= atol).all(-1)
    R = Tf[..., :3, :3]
    eye = torch.eye(3, dtype=T.dtype, device=T.device)
    ok_orth = ((R.transpose(-1, -2) @ R - eye).abs() <= atol).flatten(-2).all(-1)
    ok_det = (torch.linalg.det(R) - 1.0).abs() <= atol
    return finite & ok_bottom & ok_orth & ok_det
