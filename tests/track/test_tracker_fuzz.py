"""Issue 37: the Tracker driven with random bad inputs (seeded, a fixed number of cases): every one is refused
with a typed `TrackerInputError`, leaves the tracker's state exactly as it was, and never yields a NaN pose;
the valid updates between them give the same poses as a twin tracker that never saw a bad input."""

import numpy as np
import pytest

from kinefuse.track.config import TrackerConfig
from kinefuse.track.inputs import HapticRecord, TrackerInputError
from kinefuse.track.tracker import Tracker

N_CASES = 60
FIELDS = ("joint_pos", "joint_vel", "contact", "force", "ft_available")


def _record(fr) -> HapticRecord:
    h = fr["haptics"][:, -1]
    return HapticRecord(h[:, 0], h[:, 1], h[:, 2], h[:, 3:6], h[:, 6])


def _tracker(tiny_run, frames, palm) -> Tracker:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the smoke run has no calibration
        t = Tracker.from_run(
            tiny_run, K=frames[0]["K"], T_cam_palm=palm, config=TrackerConfig(runtime="torch")
        )
    t.reset(frames[0]["T_cam_obj"])
    return t


def _state(t: Tracker) -> dict:
    steps = list(t.history._steps)
    return {
        "T": None if t.T is None else t.T.copy(),
        "T_cam_palm": None if t.T_cam_palm is None else t.T_cam_palm.copy(),
        "clock": t.clock.last,
        "image_hw": t.image_hw,
        "steps": np.stack(steps) if steps else None,
        "last_ok": None if t._last_ok is None else t._last_ok.copy(),
        "lost_since_try": t._lost_since_try,
        "register_next": t._register_next,
        "tips": None if t._tips is None else t._tips.copy(),
    }


def _same(a: dict, b: dict) -> bool:
    def eq(x, y):
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            return x is not None and y is not None and np.array_equal(x, y)
        return x == y

    return all(eq(a[k], b[k]) for k in a)


def _bad_field(rng, rec: HapticRecord, n_joints: int) -> tuple[HapticRecord, str]:
    """One field of a valid record made bad at a random joint: non-finite, finite but huge, outside its
    physical range, not 0/1, of the wrong shape or not numbers."""
    name = FIELDS[rng.integers(len(FIELDS))]
    a = np.array(getattr(rec, name), dtype=np.float64)
    j = int(rng.integers(n_joints))
    kind = rng.choice(["nan", "inf", "huge", "range", "shape", "text"])
    if kind == "nan":
        a.flat[j] = np.nan
    elif kind == "inf":
        a.flat[j] = rng.choice([np.inf, -np.inf])
    elif kind == "huge":
        a.flat[j] = rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(4, 38)
    elif kind == "range":  # past the hand's limits, the speed or force bound; 0/1 flags get 0.5 or 2
        sign = rng.choice([-1.0, 1.0])
        past = {
            "joint_pos": a.flat[j] + sign * rng.uniform(0.6, 90.0),
            "joint_vel": sign * rng.uniform(101.0, 1e4),
            "force": sign * rng.uniform(501.0, 1e6),
        }
        a.flat[j] = past.get(name, rng.choice([0.5, 2.0]))
    elif kind == "shape":
        a = a[:-1]
    else:
        a = np.array(["x"] * a.size).reshape(a.shape)
    return HapticRecord(**{**rec.__dict__, name: a}), f"haptics.{name} ({kind})"


def _bad_update(rng, fr, t_next: float, t_last: float, n_joints: int):
    """(rgb, depth, haptics, timestamp, haptics_timestamp, what) of one random bad update."""
    rgb, depth, rec = fr["rgb"].copy(), fr["depth"].copy(), _record(fr)
    hts = None
    H, W = depth.shape
    u, v = int(rng.integers(W)), int(rng.integers(H))
    which = rng.integers(7)
    if which == 0:
        rec, what = _bad_field(rng, rec, n_joints)
    elif which == 1:
        kind = rng.choice(["nan", "inf", "negative", "millimetres", "integer", "shape"])
        what = f"depth ({kind})"
        if kind == "nan":
            depth[v, u] = np.nan
        elif kind == "inf":
            depth[v, u] = np.inf
        elif kind == "negative":
            depth[v, u] = -rng.uniform(0.01, 5.0)
        elif kind == "millimetres":
            depth = depth * 1000.0
        elif kind == "integer":
            depth = np.round(depth * 1000).astype(np.uint16)
        else:
            depth = depth[:, :-1]
    elif which == 2:
        kind = rng.choice(["float", "gray", "size"])
        what = f"rgb ({kind})"
        rgb = {"float": rgb.astype(np.float32) / 255, "gray": rgb[..., 0], "size": rgb[:-1]}[kind]
    elif which == 3:
        kind = rng.choice(["repeat", "earlier", "nan", "inf", "text", "none", "array"])
        what = f"timestamp ({kind})"
        t_next = {
            "repeat": t_last,
            "earlier": t_last - rng.uniform(0.001, 1.0),
            "nan": float("nan"),
            "inf": float("inf"),
            "text": "0.5",
            "none": None,
            "array": np.array([t_next]),
        }[kind]
    elif which == 4:
        kind = rng.choice(["future", "nan", "text"])
        what = f"haptics_timestamp ({kind})"
        hts = {"future": t_next + rng.uniform(0.2, 100.0), "nan": float("nan"), "text": "now"}[kind]
    elif which == 5:
        what = "haptics (not a HapticRecord)"
        rec = [{"joint_pos": 0}, tuple(range(5)), np.zeros((n_joints, 7))][int(rng.integers(3))]
    else:
        kind = rng.choice(["nan", "not orthonormal", "behind", "near", "far"])
        what = f"reset ({kind})"
        T = np.array(fr["T_cam_obj"], np.float64)
        if kind == "nan":
            T[int(rng.integers(3)), 3] = np.nan
        elif kind == "not orthonormal":
            T[:3, :3] *= rng.uniform(1.1, 3.0)
        elif kind == "behind":
            T[2, 3] = -rng.uniform(0.0, 1.0)
        elif kind == "near":
            T[2, 3] = rng.uniform(0.0011, 0.0499)
        else:
            T[:3, 3] *= 1000.0  # millimetres
        return T, what
    return (rgb, depth, rec, t_next, hts), what


@pytest.mark.slow
def test_random_bad_inputs_are_refused_and_leave_no_trace(tiny_run, episode):
    frames, palm = episode
    rng = np.random.default_rng(37)
    trk, twin = _tracker(tiny_run, frames, palm), _tracker(tiny_run, frames, palm)
    n_joints = trk.hand.n_joints
    t, i, seen = 0.0, 0, set()
    for case in range(N_CASES):
        if case % 3 == 0:  # a valid update between the bad ones, the same on both trackers
            fr = frames[i % len(frames)]
            a = trk.update(fr["rgb"], fr["depth"], _record(fr), t)
            b = twin.update(fr["rgb"], fr["depth"], _record(fr), t)
            assert np.all(np.isfinite(a.T_cam_obj)) and a.status in ("ok", "uncertain", "lost")
            assert np.array_equal(a.T_cam_obj, b.T_cam_obj) and (a.status, a.note) == (b.status, b.note)
            i, t = i + 1, t + 1 / 30
        fr = frames[i % len(frames)]
        bad, what = _bad_update(rng, fr, t, trk.clock.last if trk.clock.last is not None else -1.0, n_joints)
        seen.add(what.split(" ")[0])
        before = _state(trk)
        with pytest.raises(TrackerInputError) as info:
            if what.startswith("reset"):
                trk.reset(bad)
            else:
                rgb, depth, rec, ts, hts = bad
                trk.update(rgb, depth, rec, ts, haptics_timestamp=hts)
        msg = str(info.value)
        assert "\n" not in msg and msg, what
        assert _same(before, _state(trk)), f"case {case}: {what} changed the tracker's state ({msg})"
    assert len(seen) >= 6  # the table covered every input
