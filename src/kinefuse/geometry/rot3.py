"""Single 3-D rotations in float64 numpy: one vector or 3x3 matrix at a time, no torch, no batching.

For the simulator and the asset set-up, where a rotation is built per physics step or per scene and the
batched torch functions of `kinefuse.geometry.rotations` would cost more than the arithmetic. The conversions
go through MuJoCo's own routines (`mju_axisAngle2Quat`, `mju_quat2Mat`, `mju_mat2Quat`, `mju_quat2Vel`), so
the episodes are bit for bit what the generator has always written (`kinefuse.schema.GENERATOR_VERSION`);
quaternions are **wxyz** as MuJoCo's, with MuJoCo's sign (not made w >= 0). The same quantities in torch, on
any batch, are `so3_exp`, `so3_log` and `matrix_to_quat_wxyz` of `kinefuse.geometry`.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from kinefuse.errors import InputError
from kinefuse.geometry import small

__all__ = [
    "angle_between_deg",
    "matrix_to_quat_wxyz",
    "matrix_to_rotvec",
    "norm3",
    "quat_wxyz_from_z_to",
    "rotation_to_z",
    "rotvec_to_matrix",
    "unit",
]


def norm3(v: np.ndarray) -> float:
    """float(np.linalg.norm(v)) of a float64 vector, bitwise (numpy computes sqrt(v.ravel().dot(v.ravel()))),
    without the wrapper's overhead: the guided motion calls it ~25,000 times per 150-frame episode."""
    v = v.ravel(order="K")
    return math.sqrt(float(v.dot(v)))


def unit(v: np.ndarray, error: str = "unit: zero-length or non-finite vector") -> np.ndarray:
    """`v / |v|` as float64.

    Raises:
        InputError: `error` when |v| is not finite or below 1e-12.
    """
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n < 1e-12:
        raise InputError(error)
    return np.asarray(v, dtype=np.float64) / n


def rotvec_to_matrix(w: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, rad; (3,)) to a 3x3 rotation matrix; below 1e-15 rad the identity."""
    w = np.asarray(w, dtype=np.float64)
    ang = norm3(w)
    if ang < 1e-15:
        return np.eye(3)
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, w / ang, ang)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    return R.reshape(3, 3)


def matrix_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix to a unit quaternion, wxyz, MuJoCo's sign (`mju_mat2Quat`)."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return q


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix to a rotation vector (axis * angle, rad; angle in [0, pi])."""
    w = np.zeros(3)
    mujoco.mju_quat2Vel(w, matrix_to_quat_wxyz(R), 1.0)
    return w


def quat_wxyz_from_z_to(direction: np.ndarray) -> np.ndarray:
    """Unit quaternion (wxyz) of the shortest rotation taking +z onto the unit vector `direction`."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, direction))
    if c < -1.0 + 1e-9:
        return np.array([0.0, 1.0, 0.0, 0.0])
    axis = np.cross(z, direction)
    q = np.array([1.0 + c, *axis])
    return q / np.linalg.norm(q)


def rotation_to_z(axis: np.ndarray) -> np.ndarray:
    """3x3 rotation taking the unit vector `axis` to +z (the shortest rotation; 180 deg about x if -z)."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(axis, z))
    if c > 1.0 - 1e-12:
        return np.eye(3)
    if c < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    v = np.cross(axis, z)
    s = np.linalg.norm(v)
    k = v / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * K + (1 - c) * K @ K


def angle_between_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (deg) between two non-zero 3-vectors."""
    c = float(np.dot(unit(a), unit(b)))
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def rigid_fit(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The least-squares rigid motion (R, t) taking points A (N,3) to B (N,3) (Kabsch: a proper rotation,
    no scale), and its RMS residual (same unit as the points)."""
    ca, cb = A.mean(axis=0), B.mean(axis=0)
    U, _, Vt = small.svd((A - ca).T @ (B - cb))
    D = np.diag([1.0, 1.0, np.sign(small.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    resid = float(np.sqrt(np.mean(np.sum(((A - ca) @ R.T + cb - B) ** 2, axis=1))))
    return R, cb - R @ ca, resid
