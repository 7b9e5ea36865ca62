"""The contact step: where vision is blind, the touching fingertips put the estimate on the tool.

A fingertip whose contact sensor fires touches the tool, so its centre lies one fingertip radius outside the
tool's surface. `contact_step` finds the smallest rigid correction of an estimate T (camera <- object) that
makes this so for every touching fingertip: damped Gauss-Newton on the object-frame twist delta = (v, w) of
T' = T Exp(delta), with the residual of fingertip i

    e_i(delta) = sd(p_i') - r_i,   p_i' = Exp(delta)^-1 R^T (c_i - t) ~ p_i - v - w x p_i,

whose gradient is (-n_i, -(p_i x n_i)) (sd and n: the signed distance and outward normal of
`kinefuse.objects.surface.ToolSurface`). The damping keeps the directions the contacts do not constrain (a
slide along a round shaft, a roll about it) where the estimate has them, and the step is bounded
(`MAX_STEP_CM`, `MAX_STEP_DEG`): a few millimetres of correction per update, not a jump.

The Tracker (`TrackerConfig(contact_step=True)`) applies it after the refinement, scaled by how blind vision
is: `blind_weight(vis)` is 1 where the estimate's crop sees none of the tool's silhouette and 0 from
`VIS_SEEN` on, so the step never overrides a refinement that sees the tool.
"""

from __future__ import annotations

import numpy as np

from kinefuse.geometry.rot3 import matrix_to_rotvec, rotvec_to_matrix

__all__ = ["MAX_STEP_CM", "MAX_STEP_DEG", "VIS_SEEN", "blind_weight", "contact_step", "interpolate"]

MAX_STEP_CM = 0.5  # (cm) largest translation of one step
MAX_STEP_DEG = 5.0  # (deg) largest rotation of one step
VIS_SEEN = 0.5  # share of the silhouette seen from which the step has no weight
DAMPING = 0.05  # Tikhonov weight per unit residual (m^2 per m of twist, the rotation's in m^2 per rad x L^2)
ITERATIONS = 3


def blind_weight(vis: float | None) -> float:
    """How much the contact step counts for an estimate whose crop sees the share `vis` of the tool's
    silhouette: 1 at 0, falling linearly to 0 at `VIS_SEEN` (None, no crop features: 1)."""
    if vis is None or not np.isfinite(vis):
        return 1.0
    return float(np.clip(1.0 - vis / VIS_SEEN, 0.0, 1.0))


def contact_step(
    T: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    surface,
    length_m: float,
    weight: float = 1.0,
    iterations: int = ITERATIONS,
) -> np.ndarray:
    """The estimate T (4,4) corrected so the touching fingertips (`centres` (K,3) camera frame, `radii` (K,)
    m) lie on the tool's `surface` (a ToolSurface); `length_m`: the tool's length (scales the rotation's
    damping); `weight` in [0, 1] scales the step (0 returns T). Returns a new 4x4."""
    T = np.asarray(T, np.float64)
    c = np.asarray(centres, np.float64).reshape(-1, 3)
    r = np.asarray(radii, np.float64).reshape(-1)
    if weight <= 0 or len(c) == 0:
        return T.copy()
    L2 = max(float(length_m), 1e-3) ** 2 / 4.0
    damp = DAMPING * np.diag([1.0, 1.0, 1.0, L2, L2, L2])
    out = T.copy()
    for _ in range(iterations):
        R, t = out[:3, :3], out[:3, 3]
        p = (c - t) @ R  # object frame: R^T (c - t)
        sd, n = surface.query(p)
        e = sd - r
        J = np.concatenate([-n, -np.cross(p, n)], axis=1)  # K, 6
        delta = -np.linalg.solve(J.T @ J + damp, J.T @ e)
        out = _apply(out, delta)
    return _bounded(T, out, weight)


def interpolate(T0: np.ndarray, T1: np.ndarray, w: float) -> np.ndarray:
    """The pose a share w in [0, 1] of the way from T0 to T1 (translation linear, rotation along the
    geodesic)."""
    T0, T1 = np.asarray(T0, np.float64), np.asarray(T1, np.float64)
    out = np.eye(4)
    out[:3, :3] = T0[:3, :3] @ rotvec_to_matrix(w * matrix_to_rotvec(T0[:3, :3].T @ T1[:3, :3]))
    out[:3, 3] = (1.0 - w) * T0[:3, 3] + w * T1[:3, 3]
    return out


def _apply(T: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """T Exp(delta) to first order in the translation: object-frame twist (v, w)."""
    M = np.eye(4)
    M[:3, :3] = rotvec_to_matrix(delta[3:])
    M[:3, 3] = delta[:3]
    return T @ M


def _bounded(T0: np.ndarray, T1: np.ndarray, weight: float) -> np.ndarray:
    """T0 moved towards T1 by `weight`, the move clipped to MAX_STEP_CM and MAX_STEP_DEG."""
    D = np.linalg.inv(T0) @ T1
    v, w = D[:3, 3] * weight, matrix_to_rotvec(D[:3, :3]) * weight
    nv, nw = np.linalg.norm(v) * 100.0, np.degrees(np.linalg.norm(w))
    if nv > MAX_STEP_CM:
        v = v * (MAX_STEP_CM / nv)
    if nw > MAX_STEP_DEG:
        w = w * (MAX_STEP_DEG / nw)
    return _apply(T0, np.concatenate([v, w]))
