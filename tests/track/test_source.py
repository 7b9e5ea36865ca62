"""The `Source` interface (issue 18, item 5): both file sources satisfy it, tracking through a source gives
the poses of the per-frame-dict path bit for bit, and a live-style source (a plain class, frames as they
come, a missing haptic record) is tracked and reported by the same loops."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from kinefuse.data import ros
from kinefuse.data.dataset import FrameDataset
from kinefuse.data.io import read_episode
from kinefuse.errors import InputError
from kinefuse.track.inputs import HapticRecord, HapticStreamWarning
from kinefuse.track.source import (
    EpisodeSource,
    Frame,
    RecordingSource,
    Source,
    frames_of_source,
    open_source,
    track_source,
)
from kinefuse.track.tracker import Tracker
from kinefuse.tracktools.demo import frames_of, track_and_report
from kinefuse.tracktools.offline import record_of, track_frames


@pytest.fixture(scope="module")
def files(tiny_data, tmp_path_factory):
    """The tiny test episode (HDF5) and its export as an MCAP recording."""
    ep = FrameDataset(tiny_data, split="test").episodes[0]["path"]
    rec = ros.write_recording(read_episode(ep)[0], tmp_path_factory.mktemp("src") / "test.mcap")
    return ep, rec


@pytest.fixture(scope="module")
def tracker(files, tiny_run):
    arrays, _ = read_episode(files[0])
    return Tracker.from_run(tiny_run, K=arrays["K"], image_hw=arrays["rgb"].shape[1:3])


def _fields(r: HapticRecord) -> list[np.ndarray]:
    return [r.joint_pos, r.joint_vel, r.contact, r.force, r.ft_available]


@pytest.mark.slow
def test_file_sources_satisfy_the_interface(files):
    ep, rec = files
    arrays, _ = read_episode(ep)
    T, H, W = arrays["depth"].shape
    J = arrays["joint_pos"].shape[1]
    h5_frames = frames_of(arrays)
    for src, kind in (
        (EpisodeSource(ep), EpisodeSource),
        (RecordingSource(rec), RecordingSource),
        (open_source(ep), EpisodeSource),
        (open_source(rec), RecordingSource),
    ):
        assert isinstance(src, Source) and type(src) is kind
        assert src.T_init.shape == (4, 4) and src.T_cam_palm.shape == (4, 4)
        np.testing.assert_allclose(src.T_init, arrays["T_cam_obj"][0], atol=1e-12)
        frames = list(src)
        assert len(frames) == T and len(list(src)) == T  # a file source replays
        stamps = []
        for t, f in enumerate(frames):
            assert isinstance(f, Frame) and isinstance(f.haptics, HapticRecord)
            assert f.rgb.dtype == np.uint8 and f.rgb.shape == (H, W, 3)
            assert f.depth.dtype == np.float32 and f.depth.shape == (H, W)
            assert isinstance(f.timestamp, float) and f.K.shape == (3, 3) and f.T_cam_obj.shape == (4, 4)
            assert f.haptics.force.shape == (J, 3) and f.haptics.joint_pos.shape == (J,)
            assert f.haptics_timestamp is None
            np.testing.assert_array_equal(f.rgb, arrays["rgb"][t])
            np.testing.assert_array_equal(f.depth, arrays["depth"][t])  # 32FC1: lossless
            for a, b in zip(_fields(f.haptics), _fields(record_of(h5_frames[t])), strict=True):
                np.testing.assert_array_equal(a, b)
            stamps.append(f.timestamp)
        assert np.all(np.diff(stamps) > 0)
    assert RecordingSource(rec).info["frames"] == T and EpisodeSource(ep).attrs
    with pytest.raises(InputError, match="--topics: only for ROS 2 recordings"):
        open_source(ep, topics="topics.yaml")


@pytest.mark.slow
def test_tracking_through_a_source_gives_the_current_poses(files, tracker):
    """Source path vs the per-frame-dict path of before, on the same tracker: identical poses (no tolerance:
    the same images, the same float32 haptic channels, the same start pose)."""
    ep, rec = files
    arrays, _ = read_episode(ep)
    before_h5 = track_frames({"m": tracker}, frames_of(arrays))["m"]["T"]
    rec_arrays, _ = ros.read_recording(rec)
    before_rec = track_frames(
        {"m": tracker}, ros.frames_of_recording(rec_arrays), T_init=rec_arrays["T_init"]
    )
    before_rec = before_rec["m"]["T"]
    for src, before in ((EpisodeSource(ep), before_h5), (RecordingSource(rec), before_rec)):
        offline = track_frames({"m": tracker}, frames_of_source(src), T_init=src.T_init)["m"]
        np.testing.assert_array_equal(offline["T"], before)
        live = np.stack([res.T_cam_obj for _, res in track_source(tracker, src)])
        np.testing.assert_array_equal(live, before)
    np.testing.assert_allclose(before_rec, before_h5, atol=1e-6)  # test_ros_track's tolerance


class _LiveLike:
    """A source as a user writes one: no kinefuse base class, frames made as they are asked for, one frame
    whose haptic record did not arrive and haptics stamped 5 ms before their frame."""

    def __init__(self, inner: EpisodeSource, drop: int):
        self.inner, self.drop = inner, drop
        self.T_init, self.T_cam_palm = None, inner.T_cam_palm  # no start pose known: the caller's

    def __iter__(self):
        for t, f in enumerate(self.inner):
            yield Frame(
                f.rgb,
                f.depth,
                100.0 + f.timestamp,
                None if t == self.drop else f.haptics,
                f.K,
                haptics_timestamp=100.0 + f.timestamp - 0.005,
            )


@pytest.mark.slow
def test_a_live_style_source_is_tracked_and_reported(files, tracker, tiny_run, tmp_path):
    ep, _ = files
    inner = EpisodeSource(ep)
    src = _LiveLike(inner, drop=2)
    assert isinstance(src, Source)
    with pytest.raises(InputError, match="no initial pose"):
        next(track_source(tracker, src))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = list(track_source(tracker, src, T_init=inner.T_init))
    assert len(out) == len(inner) and out[0][0].timestamp == 100.0 + inner.arrays["timestamps"][0]
    assert sum(w.category is HapticStreamWarning for w in caught) == 1  # only the dropped frame
    assert all(np.all(np.isfinite(res.T_cam_obj)) for _, res in out)

    with pytest.warns(HapticStreamWarning):
        s = track_and_report(
            {"m": str(tiny_run)}, frames_of_source(src), src.T_cam_palm, tmp_path, "live", T_init=inner.T_init
        )
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert not s["ground_truth"] and summary["models"]["m"]["pos_cm_mean"] is None
    assert summary["frames"] == len(inner) and (tmp_path / "tracking.rrd").stat().st_size > 0

    class WrongK:
        T_init, T_cam_palm = inner.T_init, np.eye(4)

        def __iter__(self):
            for f in inner:
                yield Frame(f.rgb, f.depth, f.timestamp, f.haptics, f.K * np.array([[2.0], [2.0], [1.0]]))

    with pytest.raises(InputError, match="K differs from the tracker's"):
        next(track_source(tracker, WrongK()))


def _doc_sketch() -> str:
    """The live-source sketch of docs/ros.md (the python block that starts with "# live_source.py")."""
    from pathlib import Path

    text = (Path(__file__).parents[2] / "docs" / "ros.md").read_text(encoding="utf-8")
    blocks = [b.split("```", 1)[0] for b in text.split("```python\n")[1:]]
    (sketch,) = [b for b in blocks if b.startswith("# live_source.py")]
    return sketch


def _fake_pyrealsense2(arrays: dict, start_ms: float):
    """The few pyrealsense2 calls the sketch makes, serving an episode's frames (z16 depth, 1 mm units)."""
    import types

    rs = types.ModuleType("pyrealsense2")
    rs.stream = types.SimpleNamespace(color="color", depth="depth")
    rs.format = types.SimpleNamespace(rgb8="rgb8", z16="z16")
    rs.option = types.SimpleNamespace(global_time_enabled="global_time_enabled")
    rs.timestamp_domain = types.SimpleNamespace(global_time="global_time")
    K = arrays["K"]
    intr = types.SimpleNamespace(fx=K[0, 0], fy=K[1, 1], ppx=K[0, 2], ppy=K[1, 2])
    log = {"options": [], "stopped": False}

    class _Frame:
        def __init__(self, data, t_ms):
            self.data, self.t_ms = data, t_ms

        def get_data(self):
            return self.data

        def get_timestamp(self):
            return self.t_ms

        def get_frame_timestamp_domain(self):
            return rs.timestamp_domain.global_time

    class _Sensor:
        def supports(self, option):
            return True

        def set_option(self, option, value):
            log["options"].append((option, value))

        def get_depth_scale(self):
            return 0.001

    device = types.SimpleNamespace(query_sensors=lambda: [_Sensor(), _Sensor()], first_depth_sensor=_Sensor)
    stream = types.SimpleNamespace(
        as_video_stream_profile=lambda: types.SimpleNamespace(get_intrinsics=lambda: intr)
    )
    profile = types.SimpleNamespace(get_device=lambda: device, get_stream=lambda s: stream)

    class pipeline:  # pyrealsense2's name
        def __init__(self):
            self.t = 0

        def start(self, cfg):
            return profile

        def wait_for_frames(self):
            t, self.t = self.t, self.t + 1
            mm = np.round(arrays["depth"][t] * 1000).astype(np.uint16)
            t_ms = start_ms + arrays["timestamps"][t] * 1000.0
            return types.SimpleNamespace(
                get_color_frame=lambda: _Frame(arrays["rgb"][t], t_ms),
                get_depth_frame=lambda: _Frame(mm, t_ms),
            )

        def stop(self):
            log["stopped"] = True

    rs.pipeline = pipeline
    rs.config = lambda: types.SimpleNamespace(enable_stream=lambda *a: None)
    rs.align = lambda to: types.SimpleNamespace(process=lambda frames: frames)
    return rs, log


@pytest.mark.slow
def test_the_docs_realsense_sketch_is_a_source(files, tracker, monkeypatch):
    """docs/ros.md's RealSense + driver sketch, run against a stand-in for pyrealsense2 that serves the tiny
    episode: it is a Source, pairs frames with the driver's latest reading and is tracked by track_source.
    (What it checks is the sketch's contract with kinefuse, not the RealSense API.)"""
    import sys
    import types

    ep, _ = files
    src_h5 = EpisodeSource(ep)
    arrays = src_h5.arrays
    start = 1.7e9
    rs, log = _fake_pyrealsense2(arrays, start * 1000.0)
    monkeypatch.setitem(sys.modules, "pyrealsense2", rs)
    live = types.ModuleType("live_source")
    exec(compile(_doc_sketch(), "docs/ros.md:live_source.py", "exec"), live.__dict__)

    hand = live.HandSamples()
    frames = list(src_h5)
    for f in frames:  # the driver's readings, 3 ms before each frame
        hand.put(start + f.timestamp - 0.003, f.haptics)
    source = live.RealSenseSource(hand, T_init=src_h5.T_init, T_cam_palm=src_h5.T_cam_palm)
    assert isinstance(source, Source) and np.allclose(source.K, arrays["K"])
    assert log["options"] == [("global_time_enabled", 1)] * 2
    n = 4
    got = []
    for k, (frame, res) in enumerate(track_source(tracker, source)):
        got.append((frame, res))
        if k == n - 1:
            break  # a live source runs until stopped: leaving the loop closes it
    assert log["stopped"] and not source.running
    for (frame, res), f in zip(got, frames, strict=False):
        assert frame.rgb.dtype == np.uint8 and frame.depth.dtype == np.float32
        np.testing.assert_allclose(frame.depth, f.depth, atol=5e-4)  # z16 millimetres
        assert frame.haptics is f.haptics  # the driver's latest reading at or before the frame
        assert abs(frame.haptics_timestamp - (frame.timestamp - 0.003)) < 1e-5
        assert np.all(np.isfinite(res.T_cam_obj))
