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
from kinefuse.track.demo import frames_of, track_and_report
from kinefuse.track.inputs import HapticRecord, HapticStreamWarning
from kinefuse.track.offline import record_of, track_frames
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
    assert (
        len(out) == len(inner) and [f.timestamp for f, _ in out][0] == 100.0 + inner.arrays["timestamps"][0]
    )
    assert [w.category for w in caught] == [HapticStreamWarning]  # only the dropped frame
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
