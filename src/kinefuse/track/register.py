"""Registration: the tool's pose from one frame without a starting pose (`Tracker.reset(None)`, and recovery
after the tracker lost the tool).

Prior: the tool lies between the hand's fingertips. Their centroid (camera frame, through the hand-eye
transform T_cam_palm) is the centre prior and their principal direction the long-axis prior (the fingers
hold the tool along its length; sign unknown: `kinefuse.track.handcheck.fingertip_prior`). A last confident
pose, where there is one (recovery), adds its own centre and axis as a second prior and fixes the sign of
both: the tool does not turn end for end in the hand between a confident update and a loss.

Hypotheses: for each prior, long axes in a cone around the prior axis and its opposite (`CONE_DEG`), rolls
about the axis, centres shifted along the axis (the grip is not at the tool's centre). Each is refined
(`COARSE_ITERS` passes, batched) and scored with the tracker's confidence (`kinefuse.track.confidence`); the
best `KEEP` are refined further (`FINE_ITERS`) and scored again at their final pose; the best is kept.

End for end: a pose and its flip (the tool turned 180 deg about an axis across it) have nearly the same
silhouette and depth, so the score barely separates them. Without a sign (first registration) the best
pose's flip is refined as well and the one whose colours agree better with the observation (`col_fit`) is
kept, unless it scores clearly lower; with one, the pose whose axis agrees with it is kept.
"""

from __future__ import annotations

import numpy as np

CONE_DEG = 25.0  # axis directions around each prior axis (the refiner corrects ~10 deg per pass)
N_CONE = 6  # directions on the cone (plus the prior axis itself)
ROLLS = 2  # rolls about the long axis (the pencil is nearly roll-symmetric)
SHIFTS_M = (-0.02, 0.0, 0.02)  # centre shifts along the axis from the prior centre
COARSE_ITERS = 2
FINE_ITERS = 3
KEEP = 6
FLIP_SCORE_MARGIN = 0.1  # the flip is taken on better colour agreement unless it scores this much lower


def _frame_from_axis(axis: np.ndarray, tool_axis: np.ndarray, roll: float) -> np.ndarray:
    """A rotation mapping the tool's long axis (object frame) onto `axis` (camera frame), rolled by `roll`."""

    def basis(z):
        z = z / np.linalg.norm(z)
        helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        return np.stack((x, np.cross(z, x), z), axis=1)

    c, s = np.cos(roll), np.sin(roll)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    return basis(axis) @ Rz @ basis(tool_axis).T


def cone(axis: np.ndarray, half_deg: float, n: int) -> np.ndarray:
    """The axis and n unit directions at `half_deg` around it: (n+1, 3)."""
    a = axis / np.linalg.norm(axis)
    B = _frame_from_axis(a, np.array([0, 0, 1.0]), 0.0)
    th = np.radians(half_deg)
    phi = 2 * np.pi * np.arange(n) / max(n, 1)
    d = np.stack((np.sin(th) * np.cos(phi), np.sin(th) * np.sin(phi), np.full(n, np.cos(th))), axis=1)
    return np.vstack((a, d @ B.T))


def hypotheses(
    priors, tool, cone_deg=CONE_DEG, n_cone=N_CONE, rolls=ROLLS, shifts=SHIFTS_M, axis_hint=None
) -> np.ndarray:
    """Pose hypotheses (N,4,4) around priors [(centre, axis), ...] (see the module docstring); with
    `axis_hint` (3,), only the axis sign that agrees with it."""
    out = []
    tool_axis = np.asarray(tool.axis, np.float64)
    n_roll = 1 if tool.symmetry == "axis" else rolls
    for centre, axis in priors:
        signs = (1.0, -1.0)
        if axis_hint is not None:
            signs = (1.0 if np.dot(axis, axis_hint) >= 0 else -1.0,)
        for sign in signs:
            for a in cone(sign * np.asarray(axis, np.float64), cone_deg, n_cone):
                for k in range(n_roll):
                    R = _frame_from_axis(a, tool_axis, 2 * np.pi * k / n_roll)
                    for s in shifts:
                        T = np.eye(4)
                        T[:3, :3] = R
                        T[:3, 3] = np.asarray(centre) + s * a
                        out.append(T)
    return np.stack(out)


def register(
    tracker,
    rgb,
    depth_m,
    window,
    priors,
    iterations=(COARSE_ITERS, FINE_ITERS),
    keep: int = KEEP,
    axis_hint=None,
) -> tuple[np.ndarray, float, np.ndarray, dict]:
    """Best pose for one frame from hypotheses around `priors`.

    Args:
        tracker: the `kinefuse.track.Tracker` (its model, tool, K, calibration and signal tap are used).
        window: the haptic window of this frame (None for V-only).
        priors: [(centre (3,), axis (3,)), ...] in the camera frame.
        axis_hint: (3,) the tool's long axis (camera frame) of a last confident pose: fixes the axis sign.

    Returns:
        (T_cam_obj 4x4, score, features, info {"hypotheses", "kept", "scores"}).
    """
    from kinefuse.models.crops import renderable
    from kinefuse.track.confidence import FEATURES
    from kinefuse.track.inputs import MIN_TRACK_DEPTH_M

    H = hypotheses(priors, tracker.tool, axis_hint=axis_hint)
    H = H[H[:, 2, 3] >= MIN_TRACK_DEPTH_M]  # in the tracker's working range, in front of the camera
    if len(H) == 0:  # the Tracker passes only priors in that range, so that each keeps its centre hypotheses
        raise ValueError(
            f"register: no hypothesis {MIN_TRACK_DEPTH_M * 100:g} cm or more in front of the camera"
        )
    coarse, fine = iterations
    P = tracker._refine_batch(rgb, depth_m, window, H, coarse)
    s = tracker.calibration.score(tracker.tap.features())  # scores of the last pass's inputs
    ok = np.array([renderable(p) for p in P])
    s = np.where(ok, s, -1.0)
    P = np.where(ok[:, None, None], P, H)  # a diverged hypothesis is refined further from where it started
    top = np.argsort(-s)[:keep]
    P = tracker._refine_batch(rgb, depth_m, window, P[top], fine)
    P = np.where(np.array([renderable(p) for p in P])[:, None, None], P, H[top])
    tracker._refine_batch(rgb, depth_m, window, P, 1)  # one scoring pass at the final poses
    feats = tracker.tap.features()
    s2 = tracker.calibration.score(feats)
    best = int(np.argmax(s2))
    T, score, f = P[best], float(s2[best]), feats[best]
    tool_axis = np.asarray(tracker.tool.axis, np.float64)
    if axis_hint is not None:
        if np.dot(T[:3, :3] @ tool_axis, axis_hint) < 0:  # refined past 90 deg: take the flip, refined
            T = tracker._refine_batch(rgb, depth_m, window, (T @ flip(tracker.tool))[None], fine)[0]
            tracker._refine_batch(rgb, depth_m, window, T[None], 1)
            f = tracker.tap.features()[0]
            score = float(tracker.calibration.score(f))
        return T, score, f, {"hypotheses": len(H), "kept": len(top), "scores": s2.tolist(), "flipped": False}
    Tf = tracker._refine_batch(rgb, depth_m, window, (T @ flip(tracker.tool))[None], fine)
    flipped = False
    if renderable(Tf):
        tracker._refine_batch(rgb, depth_m, window, Tf, 1)
        ff = tracker.tap.features()[0]
        sf = float(tracker.calibration.score(ff))
        col = FEATURES.index("col_fit")
        if ff[col] > f[col] and sf >= score - FLIP_SCORE_MARGIN:
            T, score, f, flipped = Tf[0], sf, ff, True
    info = {"hypotheses": len(H), "kept": len(top), "scores": s2.tolist(), "flipped": flipped}
    return T, score, f, info


def flip(tool) -> np.ndarray:
    """4x4 object-frame rotation by 180 deg about an axis across the tool's long axis (end for end)."""
    a = np.asarray(tool.axis, np.float64)
    u = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    F = np.eye(4)
    F[:3, :3] = 2 * np.outer(u, u) - np.eye(3)
    return F
