"""The paper's real-world proxy metrics of a track, which need no ground truth (section IV, "Real world").

- temporal jitter: the standard deviation of the frame-to-frame position differences, mm. With
  d_t = p_t - p_{t-1} (3-vectors, t = 1..T-1) it is sqrt(mean_t |d_t - mean(d)|^2): the spread of the steps
  about the average motion, so a smooth track scores low whatever its speed and a track that shakes back and
  forth scores high.
- tracking failures: the frames whose position jumps by more than `jump_mm` from the previous frame's
  (default `FAILURE_JUMP_MM`; in-hand tool motion at 30 Hz stays well below it).
- status counts: how often the tracker kept its previous estimate, by reason (`TrackResult.status`).
"""

from __future__ import annotations

from collections import Counter

import numpy as np

FAILURE_JUMP_MM = 10.0  # (mm) a frame-to-frame position jump larger than this counts as a tracking failure


def jitter_mm(T: np.ndarray) -> float:
    """Temporal jitter of a (T, 4, 4) pose sequence, mm (0 for fewer than 3 frames)."""
    p = np.asarray(T, dtype=np.float64)[:, :3, 3] * 1000.0
    if len(p) < 3:
        return 0.0
    d = np.diff(p, axis=0)
    return float(np.sqrt(np.mean(np.sum((d - d.mean(axis=0)) ** 2, axis=1))))


def jumps_mm(T: np.ndarray) -> np.ndarray:
    """(T,) position change from the previous frame, mm (0 for frame 0)."""
    p = np.asarray(T, dtype=np.float64)[:, :3, 3] * 1000.0
    return np.concatenate([[0.0], np.linalg.norm(np.diff(p, axis=0), axis=1)])


def proxy_metrics(T: np.ndarray, status: list[str] | None = None, jump_mm: float = FAILURE_JUMP_MM) -> dict:
    """The proxy metrics of one track: jitter, failure count and frames, largest jump, status counts."""
    j = jumps_mm(T)
    fails = np.nonzero(j > jump_mm)[0]
    out = {
        "jitter_mm": jitter_mm(T),
        "failure_jump_mm": float(jump_mm),
        "failures": int(fails.size),
        "failure_frames": [int(t) for t in fails],
        "max_jump_mm": float(j.max(initial=0.0)),
    }
    if status is not None:
        out["status_counts"] = dict(Counter(status))
    return out
