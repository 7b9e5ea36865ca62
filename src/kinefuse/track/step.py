"""The tracking step: one frame refined from the previous estimate, and when that estimate is kept instead.

`kinefuse.Tracker.update` and the paper's evaluation (`kinefuse.eval.evaluate`, per-frame and sequential)
both take their steps through `refine_step`, so the streaming API and the reported numbers cannot differ in
how a step is taken (issue 17, item 2). A refinement is refused, and the previous estimate kept, when its pose
is non-finite, puts the tool's centre behind the camera (nothing can be rendered there), or moved the centre
more than `MAX_STEP_M` in one frame (implausible at camera rate: a diverged step).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# A refined pose that moved more than this in one frame is implausible at camera rate (a diverged step).
MAX_STEP_M = 0.05  # (m)


@dataclass
class Step:
    """One tracking step.

    Attributes:
        T: 4x4 float64 estimate after the step: the last iteration's pose, or `T_prev` when it was refused.
        poses: the pose after each refinement iteration, as refined (fewer than asked for when one was not
            renderable).
        note: "" or why the previous estimate was kept.
    """

    T: np.ndarray
    poses: list[np.ndarray]
    note: str = ""


def kept_because(T_prev: np.ndarray, T_new: np.ndarray) -> str:
    """Why a refinement from T_prev to T_new is refused ("" when it is accepted)."""
    from kinefuse.models.crops import renderable

    if not np.all(np.isfinite(T_new)):
        return "non-finite refinement: kept the previous pose"
    if not renderable(T_new):
        return "refinement moved the tool behind the camera: kept the previous pose"
    if np.linalg.norm(T_new[:3, 3] - T_prev[:3, 3]) > MAX_STEP_M:
        return f"refinement moved more than {MAX_STEP_M * 100:.0f} cm: kept the previous pose"
    return ""


def refine_step(
    model,
    rgb: np.ndarray,
    depth_m: np.ndarray,
    K: np.ndarray,
    T_prev: np.ndarray,
    window: np.ndarray | None,
    tool,
    iterations: int = 2,
    autocast: bool = False,
    zero_modalities=(),
    timings: dict | None = None,
    touch=None,
) -> Step:
    """Refine one frame `iterations` passes from T_prev (4x4) and apply the keep-previous rule.

    Args:
        model: a `kinefuse.models.Refiner`; window: its haptic window (J, tau, 7), ignored by a V-only model.
        zero_modalities: haptic modalities zeroed at inference (the ablations).
        timings: passed to `Refiner.refine` (per-iteration wall times).
        touch: the frame's `kinefuse.data.touch.Touch` for a model with touch channels (`Refiner.refine`).
    """
    T_prev = np.asarray(T_prev, dtype=np.float64)
    poses = model.refine(
        rgb,
        depth_m,
        K,
        T_prev,
        window if model.uses_haptics else None,
        tool,
        iterations=iterations,
        autocast=autocast,
        zero_modalities=zero_modalities,
        timings=timings,
        touch=touch,
    )
    poses = [np.asarray(p, dtype=np.float64) for p in poses]
    note = kept_because(T_prev, poses[-1])
    return Step(T_prev.copy() if note else poses[-1], poses, note)


def haptic_record(window: np.ndarray):
    """The `HapticRecord` of the newest step of a haptic window (J, tau, 7): what a live hand driver would
    have sent for that frame (the Tracker rebuilds the same window from these records)."""
    from kinefuse.track.inputs import HapticRecord

    h = np.asarray(window)[:, -1]  # J,7
    return HapticRecord(h[:, 0], h[:, 1], h[:, 2], h[:, 3:6], h[:, 6])
