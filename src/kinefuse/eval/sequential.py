"""Sequential open-loop tracking (paper section IV-B, Table I).

Frame 0 starts from the ground-truth pose; afterwards each frame's estimate is the next frame's hypothesis,
so errors accumulate. Synthetic rectangular occlusion is drawn per frame from a generator seeded by (seed,
episode, frame, ratio), so every model sees exactly the same masks. The runner takes any `step` callable, so
a trained refiner, a tracker or a test oracle plug in the same way.

Hidden windows (`window_errors`, `window_summary`): where the data hides most of the tool for a while
(`kinefuse.data.stats.hidden_windows`: >= 30 frames with visible_fraction < 0.25), the errors at the last
frame of each window, inside it, and the frames until the estimate is back (re-acquired: position <= 1 cm and
long axis <= 10 deg on 5 consecutive frames), from the per-frame errors of `track_sequence`.

What the status promises (`status_figures`, issue 33): the tracker's per-update status scored as a
controller acting on it needs it: "ok" within the task tolerance (2 cm, 20 deg of long axis), a diverged
estimate (5 cm or 45 deg of long axis) not "ok", losses (>= 10 diverged updates in a row) caught by a "lost"
or a successful re-registration (one that has not diverged) within 15 updates, and few "lost" within
tolerance.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from kinefuse.data.stats import true_runs
from kinefuse.geometry.metrics import (
    add_cm,
    adds_cm,
    angular_error_deg,
    axis_error_deg,
    position_error_cm,
    roll_error_deg,
)
from kinefuse.track.confidence import (
    DIVERGED_AXIS_DEG,
    DIVERGED_POS_CM,
    LOST_AXIS_DEG,
    LOST_POS_CM,
    within_tolerance,  # re-exported: the tolerance the status figures count
)

# Divergence thresholds of the report: an episode diverges once either error passes its limit; the same
# 5 cm / 45 deg as the tracker's status "lost" reports (kinefuse.track.confidence).
DIVERGE_POS_CM = DIVERGED_POS_CM  # (cm)
DIVERGE_ANG_DEG = DIVERGED_AXIS_DEG  # (deg)
# Re-acquired after a hidden window: both errors within these limits on REACQUIRE_HOLD_FRAMES frames in a row.
REACQUIRE_POS_CM = 1.0  # (cm)
REACQUIRE_AXIS_DEG = 10.0  # (deg) long-axis angle
REACQUIRE_HOLD_FRAMES = 5
# What the status promises: the task tolerance (both errors within it; the calibration's "lost" labels), a
# loss event (a run of diverged updates at least this long) and how soon it must be caught ("lost", or a note
# with "recovered" on an update that has not diverged, among its first EVENT_CATCH_UPDATES updates, 0.5 s at
# 30 Hz).
TOLERANCE_POS_CM = LOST_POS_CM  # (cm)
TOLERANCE_AXIS_DEG = LOST_AXIS_DEG  # (deg) long-axis angle
LOSS_EVENT_MIN_UPDATES = 10
EVENT_CATCH_UPDATES = 15
# the targets of issue 33, (comparison, bound) per `status_figures` share
STATUS_TARGETS = {
    "ok_precision": (">=", 0.97),
    "diverged_not_ok": (">=", 0.90),
    "events_caught": (">=", 0.80),
    "false_lost": ("<=", 0.02),
}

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


def reacquire_frames(
    pos_cm: np.ndarray,
    axis_deg: np.ndarray,
    end: int,
    stop: int | None = None,
    pos_max_cm: float = REACQUIRE_POS_CM,
    axis_max_deg: float = REACQUIRE_AXIS_DEG,
    hold: int = REACQUIRE_HOLD_FRAMES,
) -> int | None:
    """Frames after a hidden window until the estimate is back: r - end for the first frame r >= end from
    which position <= pos_max_cm and long-axis angle <= axis_max_deg hold on `hold` consecutive frames, all
    before `stop` (the next window's start; None = the episode's end); 0 when the first frame after the window
    already starts such a run; None when it never does (not re-acquired).

    Args:
        pos_cm, axis_deg: (T,) per-frame errors (`SequenceResult.pos_cm`, `.axis_deg`).
        end: the window's end, exclusive (its first frame after).
    """
    stop = len(pos_cm) if stop is None else min(int(stop), len(pos_cm))
    good = (np.asarray(pos_cm[:stop]) <= pos_max_cm) & (np.asarray(axis_deg[:stop]) <= axis_max_deg)
    run = 0
    for r in range(int(end), stop):
        run = run + 1 if good[r] else 0
        if run == hold:
            return r - hold + 1 - int(end)
    return None


def window_errors(seq: SequenceResult, windows: list[tuple[int, int]]) -> list[dict]:
    """Per hidden window (start, end exclusive) of one tracked episode: its frames, the errors at its last
    frame (end_cm, end_axis_deg) and averaged over it (pos_cm, axis_deg), and `reacquire_frames` (None: not
    re-acquired before the next window or the episode's end; open_at_end: the window lasts to the last
    tracked frame, so there is nothing after it to re-acquire on). The long axis is the geodesic angle for a
    tool without one."""
    axis = seq.axis_deg if seq.axis_deg is not None else seq.ang_deg
    T = len(seq.pos_cm)
    out = []
    for i, (a, b) in enumerate(windows):
        a, b = int(a), min(int(b), T)
        if b <= a:
            continue
        stop = windows[i + 1][0] if i + 1 < len(windows) else T
        open_at_end = b >= T
        out.append(
            {
                "start": a,
                "end": b,
                "frames": b - a,
                "end_cm": float(seq.pos_cm[b - 1]),
                "end_axis_deg": float(axis[b - 1]),
                "pos_cm": float(np.mean(seq.pos_cm[a:b])),
                "axis_deg": float(np.mean(axis[a:b])),
                "open_at_end": open_at_end,
                "reacquire_frames": None if open_at_end else reacquire_frames(seq.pos_cm, axis, b, stop),
            }
        )
    return out


def window_summary(per_episode: list[list[dict]]) -> dict:
    """The hidden-window figures of a set of episodes from their `window_errors` lists.

    Returns:
        windows, window_episodes (episodes with at least one); window_end_cm, window_end_axis_deg (means over
        windows of the error at their last frame); window_pos_cm, window_axis_deg (means over all frames
        inside windows); reacquire_frames (mean over the re-acquired windows), reacquire_frames_max;
        windows_reacquired, windows_not_reacquired, windows_open_at_end (counts); window_list (every window
        with its episode's position in the list). Means are None without windows (or without a re-acquired
        one).
    """
    wins = [dict(w, episode=k) for k, ws in enumerate(per_episode) for w in ws]

    def mean(key: str, rows: list[dict], weight: bool = False) -> float | None:
        if not rows:
            return None
        x = np.array([r[key] for r in rows], dtype=np.float64)
        if weight:  # a mean over frames: each window weighs its length
            return float(np.average(x, weights=[r["frames"] for r in rows]))
        return float(x.mean())

    closed = [w for w in wins if not w["open_at_end"]]
    back = [w for w in closed if w["reacquire_frames"] is not None]
    return {
        "windows": len(wins),
        "window_episodes": sum(bool(ws) for ws in per_episode),
        "window_end_cm": mean("end_cm", wins),
        "window_end_axis_deg": mean("end_axis_deg", wins),
        "window_pos_cm": mean("pos_cm", wins, weight=True),
        "window_axis_deg": mean("axis_deg", wins, weight=True),
        "reacquire_frames": mean("reacquire_frames", back),
        "reacquire_frames_max": max((w["reacquire_frames"] for w in back), default=None),
        "windows_reacquired": len(back),
        "windows_not_reacquired": len(closed) - len(back),
        "windows_open_at_end": len(wins) - len(closed),
        "window_list": wins,
    }


def diverged_updates(pos_cm: np.ndarray, axis_deg: np.ndarray) -> np.ndarray:
    """(T,) bool: the updates whose position error passes DIVERGE_POS_CM or long axis DIVERGE_ANG_DEG."""
    return (np.asarray(pos_cm) > DIVERGE_POS_CM) | (np.asarray(axis_deg) > DIVERGE_ANG_DEG)


def loss_events(diverged: np.ndarray, min_updates: int = LOSS_EVENT_MIN_UPDATES) -> list[tuple[int, int]]:
    """(start, end exclusive) of every run of at least `min_updates` consecutive diverged updates."""
    return [(a, b) for a, b in true_runs(diverged) if b - a >= min_updates]


def event_caught(status, notes, diverged, start: int, within: int = EVENT_CATCH_UPDATES) -> bool:
    """Whether a loss event starting at update `start` is caught on one of the updates start .. start +
    within - 1 (fewer at the episode's end): status "lost", or a successful re-registration, a note
    containing "recovered" on an update that has not diverged (`diverged`: the episode's
    `diverged_updates`). A re-registration whose pose has diverged is the loss, not its catch: on the hard
    benchmark's test split every loss event of the shipped tracker at 50 % occlusion starts on one."""
    stop = int(start) + int(within)
    if any(s == "lost" for s in status[start:stop]):
        return True
    return any(
        "recovered" in n and not d for n, d in zip(notes[start:stop], diverged[start:stop], strict=True)
    )


def _share(hits: int, n: int) -> float | None:
    return hits / n if n else None


def status_figures(pos_cm: list, axis_deg: list, status: list, notes: list) -> dict:
    """What the status promises, over a set of tracked episodes (one entry per episode in each list: the
    per-update position error (cm), long-axis angle (deg), status and TrackResult note).

    Returns:
        ok_precision: of the updates reported "ok", the share `within_tolerance` (None without "ok");
        ok_updates (count). diverged_not_ok: of the `diverged_updates`, the share reported "uncertain" or
        "lost" (None without any). events_caught: of the `loss_events` (runs of >= LOSS_EVENT_MIN_UPDATES
        diverged updates within an episode), the share `event_caught` (None without any); loss_events,
        loss_events_caught, loss_events_from_recovery (counts: the events whose first update is a
        re-registration, noted "recovered": the recovery itself put the estimate off). false_lost: of the
        updates within tolerance, the share reported "lost" (None without any); tolerance_updates (count).
    """
    within, diverged, stat, caught, from_recovery = [], [], [], [], 0
    for pos, axis, st, nt in zip(pos_cm, axis_deg, status, notes, strict=True):
        st = np.asarray(st, dtype=object)
        if not (len(pos) == len(axis) == len(st) == len(nt)):
            raise ValueError(
                f"status_figures: {len(pos)} errors, {len(axis)} angles, {len(st)} statuses, {len(nt)} notes"
            )
        d = diverged_updates(pos, axis)
        within.append(within_tolerance(pos, axis))
        diverged.append(d)
        stat.append(st)
        events = loss_events(d)
        caught += [event_caught(list(st), list(nt), d, a) for a, _ in events]
        from_recovery += sum("recovered" in nt[a] for a, _ in events)
    w = np.concatenate(within) if within else np.zeros(0, bool)
    d = np.concatenate(diverged) if diverged else np.zeros(0, bool)
    s = np.concatenate(stat) if stat else np.zeros(0, object)
    ok, lost = s == "ok", s == "lost"
    return {
        "ok_precision": _share(int(np.sum(ok & w)), int(ok.sum())),
        "ok_updates": int(ok.sum()),
        "diverged_not_ok": _share(int(np.sum(d & ~ok)), int(d.sum())),
        "events_caught": _share(int(sum(caught)), len(caught)),
        "loss_events": len(caught),
        "loss_events_caught": int(sum(caught)),
        "loss_events_from_recovery": int(from_recovery),
        "false_lost": _share(int(np.sum(w & lost)), int(w.sum())),
        "tolerance_updates": int(w.sum()),
    }
