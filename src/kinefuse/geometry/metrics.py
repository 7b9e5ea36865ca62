"""Pose-error metrics, plain numpy, in the units of the paper's tables (cm, degrees, percent).

Every pose function accepts one pose (4x4 `T_cam_obj`) or a batch (Nx4x4) for both estimate and ground
truth, and returns a float or an (N,) float64 array. Model points are in the object frame, metres.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from kinefuse.errors import InputError
from kinefuse.geometry.rotations import geodesic_angle, matrix_to_quat_wxyz

__all__ = [
    "position_error_cm",
    "angular_error_deg",
    "axis_error_deg",
    "roll_error_deg",
    "add_cm",
    "adds_cm",
    "add_or_adds_cm",
    "add_auc",
    "SYMMETRIES",
]

#: Symmetry labels of `kinefuse.objects.Tool.symmetry`: none, or continuous rotation about the tool axis.
SYMMETRIES = ("none", "axis")


def _poses(T_est: np.ndarray, T_gt: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Both as Nx4x4 float64 and whether the input was a single pose."""
    A = np.asarray(T_est, dtype=np.float64)
    B = np.asarray(T_gt, dtype=np.float64)
    for name, X in (("T_est", A), ("T_gt", B)):
        if X.ndim not in (2, 3) or X.shape[-2:] != (4, 4):
            raise InputError(f"{name} must have shape 4x4 or Nx4x4, got {X.shape}")
        if not np.all(np.isfinite(X)):
            raise InputError(f"{name} has non-finite entries")
    if A.shape != B.shape:
        raise InputError(f"T_est {A.shape} and T_gt {B.shape} must have the same shape")
    single = A.ndim == 2
    return A.reshape(-1, 4, 4), B.reshape(-1, 4, 4), single


def _out(x: np.ndarray, single: bool) -> float | np.ndarray:
    return float(x[0]) if single else x


def _model_points(model_points_m: np.ndarray) -> np.ndarray:
    P = np.asarray(model_points_m, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] == 0:
        raise InputError(f"model_points_m must have shape Mx3 with M >= 1, got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise InputError("model_points_m has non-finite entries")
    return P


def _transform(T: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Nx4x4, Mx3 -> NxMx3."""
    return P[None] @ T[:, :3, :3].transpose(0, 2, 1) + T[:, None, :3, 3]


def _unit_axis(axis, who: str) -> np.ndarray:
    """`axis` as a unit 3-vector; anything else (None, wrong shape, zero, non-finite) is an InputError."""
    a = np.asarray(axis if axis is not None else np.zeros(0), dtype=np.float64)
    n = np.linalg.norm(a) if a.shape == (3,) else 0.0
    if a.shape != (3,) or not np.isfinite(n) or n < 1e-12:
        raise InputError(f"{who}: axis must be a non-zero finite 3-vector, got {axis!r}")
    return a / n


def position_error_cm(T_est: np.ndarray, T_gt: np.ndarray) -> float | np.ndarray:
    """Translation error |t_est - t_gt|, cm.

    Args:
        T_est: 4x4 or Nx4x4 estimated `T_cam_obj` (m).
        T_gt: same shape, ground truth.

    Returns:
        float or (N,) error, cm.
    """
    A, B, single = _poses(T_est, T_gt)
    return _out(100.0 * np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=-1), single)


def angular_error_deg(
    T_est: np.ndarray, T_gt: np.ndarray, symmetry: str = "none", axis: np.ndarray | None = None
) -> float | np.ndarray:
    """Geodesic rotation error, degrees in [0, 180]; symmetry-aware.

    For `symmetry="none"` it is the angle of R_est^T R_gt. For `symmetry="axis"` (continuous rotational
    symmetry about `axis`, object frame) it is the minimum over the symmetry group,
    min_phi angle(R_est, R_gt Rot(axis, phi)), which equals the angle between R_est a and R_gt a.

    Args:
        T_est: 4x4 or Nx4x4 estimated poses.
        T_gt: same shape, ground truth.
        symmetry: "none" or "axis".
        axis: (3,) symmetry axis in the object frame (any non-zero length); required for "axis".

    Returns:
        float or (N,) error, degrees.
    """
    A, B, single = _poses(T_est, T_gt)
    if symmetry == "none":
        err = geodesic_angle(A[:, :3, :3], B[:, :3, :3])
    elif symmetry == "axis":
        if axis is None:
            raise InputError('angular_error_deg: symmetry="axis" needs the object-frame axis')
        a = _unit_axis(axis, "angular_error_deg")
        ae, ag = A[:, :3, :3] @ a, B[:, :3, :3] @ a
        # atan2(|a x b|, a.b): accurate at 0 and 180 degrees, unlike acos.
        err = np.arctan2(np.linalg.norm(np.cross(ae, ag), axis=-1), np.sum(ae * ag, axis=-1))
    else:
        raise InputError(f"angular_error_deg: symmetry must be one of {SYMMETRIES}, got {symmetry!r}")
    return _out(np.degrees(err), single)


def axis_error_deg(T_est: np.ndarray, T_gt: np.ndarray, axis: np.ndarray) -> float | np.ndarray:
    """Angle between the tool's long axis under both poses, degrees in [0, 180]: the rotation error that does
    not count roll about the axis (what a 64 px crop of a thin tool can observe)."""
    return angular_error_deg(T_est, T_gt, "axis", axis)


def roll_error_deg(T_est: np.ndarray, T_gt: np.ndarray, axis: np.ndarray) -> float | np.ndarray:
    """Roll about the tool's axis left in the error, degrees in [0, 180]: the twist angle of the swing-twist
    decomposition of R_gt^T R_est about the object-frame `axis` (the geodesic angle counts swing and roll
    together; for a pure roll it equals this, for a pure tilt this is 0)."""
    A, B, single = _poses(T_est, T_gt)
    a = _unit_axis(axis, "roll_error_deg")
    q = np.asarray(matrix_to_quat_wxyz(np.swapaxes(B[:, :3, :3], -1, -2) @ A[:, :3, :3]))
    twist = q[:, 1:] @ a
    return _out(np.degrees(2.0 * np.arctan2(np.abs(twist), np.abs(q[:, 0]))), single)


def add_cm(T_est: np.ndarray, T_gt: np.ndarray, model_points_m: np.ndarray) -> float | np.ndarray:
    """ADD: mean distance between corresponding model points under both poses, cm.

    Hinterstoisser et al. 2012, "Model based training, detection and pose estimation of texture-less 3D
    objects"; BOP toolkit `add` (Hodan et al.).

    Args:
        T_est: 4x4 or Nx4x4 estimated poses.
        T_gt: same shape, ground truth.
        model_points_m: Mx3 model points, object frame, m.

    Returns:
        float or (N,) ADD, cm.
    """
    A, B, single = _poses(T_est, T_gt)
    P = _model_points(model_points_m)
    d = np.linalg.norm(_transform(A, P) - _transform(B, P), axis=-1)
    return _out(100.0 * d.mean(axis=-1), single)


def adds_cm(T_est: np.ndarray, T_gt: np.ndarray, model_points_m: np.ndarray) -> float | np.ndarray:
    """ADD-S: mean distance from each ground-truth model point to the nearest estimated one, cm.

    Hinterstoisser et al. 2012; computed as the BOP toolkit's `adi` (Hodan et al.): a KD-tree on the
    estimated points, queried with the ground-truth points.

    Always <= ADD. Use for symmetric objects.

    Args:
        T_est: 4x4 or Nx4x4 estimated poses.
        T_gt: same shape, ground truth.
        model_points_m: Mx3 model points, object frame, m.

    Returns:
        float or (N,) ADD-S, cm.
    """
    A, B, single = _poses(T_est, T_gt)
    P = _model_points(model_points_m)
    pe, pg = _transform(A, P), _transform(B, P)
    out = np.empty(len(A))
    for i in range(len(A)):
        dist, _ = cKDTree(pe[i]).query(pg[i], k=1)
        out[i] = dist.mean()
    return _out(100.0 * out, single)


def add_or_adds_cm(
    T_est: np.ndarray, T_gt: np.ndarray, model_points_m: np.ndarray, symmetry: str = "none"
) -> float | np.ndarray:
    """Symmetry-aware ADD, cm: ADD for `symmetry="none"`, ADD-S for symmetric objects (`"axis"`).

    This is the "ADD(-S)" of PoseCNN / BOP tables.

    Args:
        T_est: 4x4 or Nx4x4 estimated poses.
        T_gt: same shape, ground truth.
        model_points_m: Mx3 model points, object frame, m.
        symmetry: "none" or "axis" (as `Tool.symmetry`).

    Returns:
        float or (N,) error, cm.
    """
    if symmetry == "none":
        return add_cm(T_est, T_gt, model_points_m)
    if symmetry == "axis":
        return adds_cm(T_est, T_gt, model_points_m)
    raise InputError(f"add_or_adds_cm: symmetry must be one of {SYMMETRIES}, got {symmetry!r}")


def add_auc(errors_cm: np.ndarray, max_cm: float = 10.0, step_cm: float = 0.1) -> float:
    """Area under the accuracy-threshold curve of ADD or ADD-S errors, in PERCENT (0-100).

    Accuracy(x) = fraction of errors <= x, for thresholds x = 0, step, ..., max (0-10 cm in 1 mm steps by
    default), integrated with the trapezoid rule and divided by max: as PoseCNN's YCB-Video protocol and
    FoundationPose (Wen et al. 2024), which report ADD / ADD-S AUC in percent. All-zero errors give 100,
    all errors above max give 0. Errors of +inf (e.g. a lost track) count as failures.

    Args:
        errors_cm: (N,) errors, cm, >= 0 (NaN is refused).
        max_cm: largest threshold, cm.
        step_cm: threshold step, cm; must divide max_cm.

    Returns:
        AUC, percent in [0, 100].
    """
    e = np.asarray(errors_cm, dtype=np.float64).reshape(-1)
    if e.size == 0:
        raise InputError("add_auc: errors_cm is empty")
    if np.any(np.isnan(e)) or np.any(e < 0):
        raise InputError("add_auc: errors_cm must be >= 0 and not NaN")
    if not (np.isfinite(max_cm) and np.isfinite(step_cm) and max_cm > 0 and 0 < step_cm <= max_cm):
        raise InputError(f"add_auc: need 0 < step_cm <= max_cm, got step {step_cm!r}, max {max_cm!r}")
    n_steps = max_cm / step_cm
    if abs(n_steps - round(n_steps)) > 1e-6:
        raise InputError(f"add_auc: step_cm {step_cm} must divide max_cm {max_cm}")
    thresholds = np.linspace(0.0, max_cm, int(round(n_steps)) + 1)
    acc = np.searchsorted(np.sort(e), thresholds, side="right") / e.size
    return float(100.0 * np.trapezoid(acc, thresholds) / max_cm)
