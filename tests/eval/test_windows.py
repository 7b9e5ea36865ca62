"""Hidden windows in the sequential evaluation: the windows found in the data's visible fraction, the error at
their end and inside them, the frames to re-acquire after them; on synthetic arrays, then end to end on a tiny
generated episode with a window."""

import numpy as np
import pytest

from kinefuse import schema as S
from kinefuse.cli.evaluate import window_table
from kinefuse.data.dataset import FrameDataset
from kinefuse.data.io import EpisodeReader
from kinefuse.data.stats import hidden_windows
from kinefuse.eval import evaluate as ev
from kinefuse.eval.sequential import (
    SequenceResult,
    reacquire_frames,
    track_sequence,
    window_errors,
    window_summary,
)
from kinefuse.objects import get_tool


def test_a_window_is_30_frames_below_a_quarter_visible():
    vis = np.ones(200, np.float32)
    vis[10:39] = 0.0  # 29 frames: too short
    vis[50:80] = 0.2  # 30 frames: a window
    vis[100:160] = 0.0
    vis[120] = 0.25  # a quarter visible is not hidden: splits 100-160 into 20 + 39 frames
    vis[190:] = 0.1  # runs to the end: 10 frames
    assert hidden_windows(vis) == [(50, 80), (121, 160)]
    assert hidden_windows(vis, min_frames=10) == [(10, 39), (50, 80), (100, 120), (121, 160), (190, 200)]
    assert hidden_windows(np.ones(50)) == [] and hidden_windows(np.zeros(30)) == [(0, 30)]


def test_reacquire_needs_5_good_frames_in_a_row_before_the_next_window():
    pos = np.full(40, 3.0)
    axis = np.zeros(40)
    assert reacquire_frames(pos, axis, 10) is None  # never back within 1 cm
    pos[10:] = 0.5
    assert reacquire_frames(pos, axis, 10) == 0  # back on the first frame after the window
    pos[12] = 1.01  # a bad frame: the 5 good ones start after it
    assert reacquire_frames(pos, axis, 10) == 3
    axis[15] = 10.5  # the long axis counts too
    assert reacquire_frames(pos, axis, 10) == 6
    assert reacquire_frames(pos, axis, 10, stop=20) is None  # only 4 good frames before the next window
    assert reacquire_frames(pos, axis, 10, stop=21) == 6
    assert reacquire_frames(pos, axis, 10, hold=1) == 0
    assert reacquire_frames(np.full(38, 0.2), np.zeros(38), 35) is None  # 3 frames left: not enough


def _seq(pos: np.ndarray, axis: np.ndarray) -> SequenceResult:
    T = len(pos)
    eye = np.broadcast_to(np.eye(4), (T, 4, 4))
    z = np.zeros(T)
    return SequenceResult(eye, eye, np.asarray(pos, float), z, z, z, None, np.asarray(axis, float), z)


def test_window_errors_and_their_summary():
    pos = np.zeros(100)
    axis = np.zeros(100)
    pos[20:50] = np.arange(1, 31) * 0.1  # drifts 1 mm per hidden frame: 3 cm at the window's last frame
    axis[20:50] = 12.0
    pos[50:53] = 1.5  # back after 3 frames
    pos[60:90] = 2.0  # a second window, never back
    pos[90:] = 2.0
    seq = _seq(pos, axis)
    ws = window_errors(seq, [(20, 50), (60, 90)])
    assert [w["frames"] for w in ws] == [30, 30]
    assert ws[0]["end_cm"] == pytest.approx(3.0) and ws[0]["end_axis_deg"] == 12.0
    assert ws[0]["pos_cm"] == pytest.approx(1.55) and ws[0]["reacquire_frames"] == 3
    assert ws[1]["end_cm"] == 2.0 and ws[1]["reacquire_frames"] is None and not ws[1]["open_at_end"]
    cut = window_errors(_seq(pos[:80], axis[:80]), [(20, 50), (60, 80)])  # tracked up to frame 80
    assert cut[1]["open_at_end"] and cut[1]["reacquire_frames"] is None
    s = window_summary([ws, [], cut])
    assert s["windows"] == 4 and s["window_episodes"] == 2
    assert s["window_end_cm"] == pytest.approx((3.0 + 2.0 + 3.0 + 2.0) / 4)
    assert s["window_end_axis_deg"] == pytest.approx(6.0)
    assert s["window_pos_cm"] == pytest.approx((1.55 * 30 + 2.0 * 30 + 1.55 * 30 + 2.0 * 20) / 110)
    assert s["reacquire_frames"] == 3.0 and s["reacquire_frames_max"] == 3
    assert (s["windows_reacquired"], s["windows_not_reacquired"], s["windows_open_at_end"]) == (2, 1, 1)
    assert [w["episode"] for w in s["window_list"]] == [0, 0, 2, 2]
    none = window_summary([[], []])
    assert none["windows"] == 0 and none["window_end_cm"] is None and none["reacquire_frames"] is None
    assert len(window_table({"0.0": none})) == 1


@pytest.fixture(scope="module")
def windows_data(tmp_path_factory):
    """One tiny episode (100 frames, 96x72, guided motion) with one hidden window."""
    from kinefuse.data.generate import generate

    out = tmp_path_factory.mktemp("windows_data") / "ds"
    generate(out, episodes=1, frames=100, occluders="windows", width=96, height=72, seed=2, progress=False)
    return out


def _drifting_track(windows: list, keep_after: bool):
    """A `_track` stand-in: the true pose, except inside a window (t - start + 1 mm off along the camera's x:
    drifting 1 mm per hidden frame) and, with keep_after, 3 cm off on every frame after the first window
    (never re-acquired)."""
    from kinefuse.track.tracker import TrackResult

    def track(model, frames, tool, hand, **options):
        def step(frame, T_hyp):
            t, T = frame["frame"], np.array(frame["T_cam_obj"])
            inside = [a for a, b in windows if a <= t < b]
            if inside:
                T[0, 3] += 0.001 * (t - inside[0] + 1)
            elif keep_after and t >= windows[0][1]:
                T[0, 3] += 0.03
            return T

        res = track_sequence(step, frames, tool.model_points, tool.symmetry, tool.axis)
        return res, [TrackResult(T, [T], {}, "ok") for T in res.T_est]

    return track


def test_sequential_reports_the_windows_of_a_generated_episode(windows_data, monkeypatch):
    episodes = FrameDataset(windows_data, split="train").episodes
    with EpisodeReader(episodes[0]["path"]) as r:
        windows = hidden_windows(r.lowdim()[S.VISIBLE_FRACTION])
    assert len(windows) == 1 and 30 <= windows[0][1] - windows[0][0] <= 60
    (a, b) = windows[0]
    tool = get_tool("pencil")
    monkeypatch.setattr(ev, "_track", _drifting_track(windows, keep_after=False))
    m = ev.sequential(None, episodes, tool, ratios=(0.0,))["0.0"]
    assert m["windows"] == 1 and m["window_episodes"] == 1
    assert m["window_end_cm"] == pytest.approx(0.1 * (b - a), rel=1e-6)
    assert m["window_pos_cm"] == pytest.approx(0.1 * (b - a + 1) / 2, rel=1e-6)
    assert m["window_end_axis_deg"] == pytest.approx(0.0, abs=1e-4)  # a slide: the long axis is kept
    assert m["reacquire_frames"] == 0 and m["windows_reacquired"] == 1
    assert m["window_list"][0]["start"] == a and m["window_list"][0]["end"] == b
    lines = window_table({"0.0": m})
    assert "1 in 1 episodes" in lines[0] and len(lines) == 3 and "1/1" in lines[2]

    monkeypatch.setattr(ev, "_track", _drifting_track(windows, keep_after=True))
    m = ev.sequential(None, episodes, tool, ratios=(0.0,))["0.0"]
    assert m["windows_not_reacquired"] == 1 and m["reacquire_frames"] is None
    assert "n/a" in window_table({"0.0": m})[2]
    # tracked only up to the middle of the window: it lasts to the end, nothing to re-acquire on
    m = ev.sequential(None, episodes, tool, ratios=(0.0,), max_frames=(a + b) // 2 + 15)["0.0"]
    assert m["windows"] == 1 and m["windows_open_at_end"] == 1 and m["windows_not_reacquired"] == 0
