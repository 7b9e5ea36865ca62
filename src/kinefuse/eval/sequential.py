"""Sequential open-loop tracking (paper section IV-B, Table I).

Frame 0 starts from the ground-truth pose; afterwards each frame's estimate is the next frame's hypothesis,
so errors accumulate. Synthetic rectangular occlusion is drawn per frame from a generator seeded by (seed,
episode, frame, ratio), so every model sees exactly the same masks. The runner takes any `step` callable, so
a trained refiner, a tracker or a test oracle plug in the same way.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from kinefuse.geometry.metrics import (
    add_cm,
    adds_cm,
    angular_error_deg,
    axis_error_deg,
    position_error_cm,
    roll_error_deg,
)
from kinefuse.track.confidence import DIVERGED_AXIS_DEG, DIVERGED_POS_CM

# Divergence thresholds of the report: an episode diverges once either error passes its limit; the same
# 5 cm / 45 deg as the tracker's status "lost" reports (kinefuse.track.confidence).
DIVERGE_POS_CM = DIVERGED_POS_CM  # (cm)
DIVERGE_ANG_DEG = DIVERGED_AXIS_DEG  # (deg)

# step(frame, T_hyp) -> T_est: frame is a dict with rgb, depth, K, haptics, ... (occlusion already applied)
StepFn = Callable[[dict, np.ndarray], np.ndarray]


@dataclass
class SequenceResult:
    """Per-frame poses and errors of one tracked episode.

    Attributes:
        T_est: T,4,4 estimated T_cam_obj; T_gt: T,4,4 ground truth.
        pos_cm, ang_deg, add_cm, adds_cm: T per-frame errors.
        diverged_at: first frame whose error passed the divergence thresholds, or None.
        axis_deg, roll_deg: T long-axis angle and roll about the axis (None without the tool's axis).
    """

    T_est: np.ndarray
    T_gt: np.ndarray
    pos_cm: np.ndarray
    ang_deg: np.ndarray
    add_cm: np.ndarray
    adds_cm: np.ndarray
    diverged_at: int | None
    axis_deg: np.ndarray | None = None
    roll_deg: np.ndarray | None = None


def track_sequence(
    step: StepFn,
    frames: Iterable[dict],
    model_points: np.ndarray,
    symmetry: str = "none",
    axis: np.ndarray | None = None,
) -> SequenceResult:
    """Track an episode open loop from its first ground-truth pose.

    Args:
        step: refines one frame from a hypothesis; returns the estimate (4x4).
        frames: dicts with at least `T_cam_obj` (4x4 ground truth) and whatever `step` reads.
        model_points: N,3 object-frame points (m) for ADD / ADD-S.
        symmetry, axis: the object's symmetry, for the angular error.
    """
    est, gt = [], []
    T_hyp = None
    for frame in frames:
        T_gt = np.asarray(frame["T_cam_obj"], dtype=np.float64)
        if T_hyp is None:
            T_hyp = T_gt.copy()
        T_est = np.asarray(step(frame, T_hyp), dtype=np.float64)
        if T_est.shape != (4, 4) or not np.all(np.isfinite(T_est)):
            raise ValueError(f"step returned an invalid pose at frame {len(est)}: shape {T_est.shape}")
        est.append(T_est)
        gt.append(T_gt)
        T_hyp = T_est
    if not est:
        raise ValueError("track_sequence: no frames")
    T_est, T_gt = np.stack(est), np.stack(gt)
    pos = position_error_cm(T_est, T_gt)
    ang = angular_error_deg(T_est, T_gt, symmetry=symmetry, axis=axis)
    bad = np.nonzero((pos > DIVERGE_POS_CM) | (ang > DIVERGE_ANG_DEG))[0]
    return SequenceResult(
        T_est=T_est,
        T_gt=T_gt,
        pos_cm=pos,
        ang_deg=ang,
        add_cm=add_cm(T_est, T_gt, model_points),
        adds_cm=adds_cm(T_est, T_gt, model_points),
        diverged_at=int(bad[0]) if bad.size else None,
        axis_deg=None if axis is None else axis_error_deg(T_est, T_gt, axis),
        roll_deg=None if axis is None else roll_error_deg(T_est, T_gt, axis),
    )
