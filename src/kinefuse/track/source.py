"""Where the tracker's frames come from: the `Source` interface, the file sources, and the loops that use one.

A `Source` yields one `Frame` per camera frame: the colour image, depth aligned to it, the frame's time,
the hand's haptic record for it (aligned already: the latest sample at or before the frame), K and, when
known, the true pose. The file sources replay a recording; a live source (a camera and a robot driver,
docs/ros.md "Live use") yields frames as they arrive. Both are consumed the same way:

    src = open_source("grasp01.mcap")                  # or EpisodeSource("ep.h5"), or your live source
    trk = Tracker.from_run("kinefuse-cpu", K=K)
    for frame, result in track_source(trk, src):      # reset at src.T_init, one update per frame
        ...

`kinefuse track` runs `open_source` + `frames_of_source` into the offline outputs
(`kinefuse.tracktools.demo`).
Nothing here validates the frames: `Tracker.update` does that, with errors naming the input.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from kinefuse import schema as S
from kinefuse.errors import InputError
from kinefuse.track.inputs import HapticRecord

if TYPE_CHECKING:
    from kinefuse.track.tracker import Tracker, TrackResult


@dataclass(frozen=True)
class Frame:
    """One camera frame and what goes with it.

    Attributes:
        rgb: HxWx3 uint8, RGB order.
        depth: HxW float32 metres aligned to rgb, 0 = invalid.
        timestamp: the frame's time (s), strictly increasing along a source.
        haptics: the hand's haptic record for this frame, or None when none arrived (the tracker then uses
            zeros with ft_available = 0: the sensor-failure case).
        K: 3x3 intrinsics (px) of rgb.
        T_cam_obj: the tool's true pose (4x4, camera frame) where known (simulation, a mocap or tag
            reference); None otherwise.
        haptics_timestamp: when the haptic record was measured (s, the frame's clock); None = at the frame
            (a file source has aligned it already). The tracker treats a record older than 0.1 s as missing.
    """

    rgb: np.ndarray
    depth: np.ndarray
    timestamp: float
    haptics: HapticRecord | None
    K: np.ndarray
    T_cam_obj: np.ndarray | None = None
    haptics_timestamp: float | None = None


@runtime_checkable
class Source(Protocol):
    """Anything that yields `Frame`s, with the pose to start tracking from.

    Attributes:
        T_init: the tool's pose (4x4, camera frame) at the first frame, where the source knows it (a
            recording's ground truth or initial-pose topic); None = the caller passes one to `track_source`.
        T_cam_palm: the palm in the camera frame (4x4; a wrist camera's hand-eye calibration), used only to
            draw the hand in the Rerun recording; identity when unknown.

    Iterating yields the frames in time order. File sources can be iterated again; a live source may yield
    once, for as long as it runs (release the hardware in a `finally` of its `__iter__`).
    """

    T_init: np.ndarray | None
    T_cam_palm: np.ndarray

    def __iter__(self) -> Iterator[Frame]: ...


class ArraySource:
    """A source over episode arrays in memory (the HDF5 schema's keys, as `read_episode` and
    `kinefuse.data.ros.read_recording` return them).

    The haptic record of frame t is frame t's own sample (the newest step of `haptic_tensors`' window; the
    tracker builds the tau-step history itself), so tracking a source gives the poses of tracking the arrays.
    """

    def __init__(self, arrays: dict[str, np.ndarray], T_init: np.ndarray | None = None, name: str = "arrays"):
        from kinefuse.data.haptics import haptic_tensors

        self.arrays = arrays
        self.name = name
        gt = arrays.get(S.T_CAM_OBJ)
        if T_init is None:
            T_init = arrays.get("T_init", None if gt is None else gt[0])
        self.T_init = None if T_init is None else np.asarray(T_init, dtype=np.float64)
        self.T_cam_palm = np.asarray(arrays.get(S.T_CAM_PALM, np.eye(4)), dtype=np.float64)
        self._steps = haptic_tensors(arrays, tau=1)[:, :, -1]  # T, J, 7: frame t's own record

    def __len__(self) -> int:
        return len(self.arrays[S.RGB])

    def __iter__(self) -> Iterator[Frame]:
        a = self.arrays
        gt = a.get(S.T_CAM_OBJ)
        K = np.asarray(a[S.K], dtype=np.float64)
        for t in range(len(self)):
            h = self._steps[t]
            yield Frame(
                rgb=np.asarray(a[S.RGB][t], dtype=np.uint8),
                depth=np.asarray(a[S.DEPTH][t], dtype=np.float32),
                timestamp=float(a[S.TIMESTAMPS][t]),
                haptics=HapticRecord.from_channels(h),
                K=K,
                T_cam_obj=None if gt is None else gt[t],
            )


class EpisodeSource(ArraySource):
    """An HDF5 episode file (docs/dataset.md), read whole and validated by `kinefuse.data.io.read_episode`;
    tracking starts from its first true pose. `attrs`: the file's attributes."""

    def __init__(self, path: str | os.PathLike):
        from kinefuse.data.io import read_episode

        arrays, self.attrs = read_episode(path)
        super().__init__(arrays, name=Path(path).name)


class RecordingSource(ArraySource):
    """A ROS 2 recording (MCAP file or rosbag2 folder) read and aligned by
    `kinefuse.data.ros.read_recording` (topics per `topics`: a `TopicMap`, a YAML/JSON file or None for the
    defaults); tracking starts from its initial-pose topic or first ground-truth pose. `info`: what the
    reader found (frames, rate, topics, F/T dropouts)."""

    def __init__(self, path: str | os.PathLike, topics=None, hand=None):
        from kinefuse.data import ros

        if not isinstance(topics, ros.TopicMap):
            topics = ros.load_topic_map(topics)
        arrays, self.info = ros.read_recording(path, topics, hand)
        super().__init__(arrays, name=Path(path).name)


def open_source(path: str | os.PathLike, topics: str | os.PathLike | None = None, hand=None) -> ArraySource:
    """The file source of `path`: a `RecordingSource` for an .mcap file or rosbag2 folder, else an
    `EpisodeSource` (HDF5). `topics` (a topic map file) and `hand` (the HandSpec whose joints the recording's
    haptics list; None: our hand) are only for recordings.

    Raises:
        InputError: a bad file (as the readers raise it), or `topics` given for an HDF5 episode.
    """
    from kinefuse.data import ros

    if ros.is_recording(path):
        return RecordingSource(path, topics, hand)
    if topics is not None:
        raise InputError(f"--topics: only for ROS 2 recordings (.mcap or a rosbag2 folder), not {path}")
    return EpisodeSource(path)


def track_source(
    tracker: Tracker, source: Source, T_init: np.ndarray | None = None
) -> Iterator[tuple[Frame, TrackResult]]:
    """Track a source as it yields: reset `tracker` at `T_init` (default `source.T_init`), then yield
    (frame, TrackResult) for every frame: one `Tracker.update` each, with the frame's haptics timestamp.

    Raises:
        InputError: no start pose (neither argument nor source has one), or a frame whose K is not the
            tracker's; `TrackerInputError` from `Tracker.update` for a malformed frame.
    """
    T0 = source.T_init if T_init is None else T_init
    if T0 is None:
        raise InputError("track_source: the source has no initial pose (T_init); pass T_init")
    tracker.reset(T0)
    for frame in source:
        if not np.allclose(frame.K, tracker.K, rtol=1e-9, atol=1e-9):
            raise InputError(
                "track_source: a frame's K differs from the tracker's (build it with the source's K)"
            )
        res = tracker.update(
            frame.rgb, frame.depth, frame.haptics, frame.timestamp, haptics_timestamp=frame.haptics_timestamp
        )
        yield frame, res


def frames_of_source(source: Source) -> list[dict]:
    """All frames of a (finite) source as the per-frame dicts of `kinefuse.tracktools.offline` (rgb, depth, K,
    T_cam_obj, timestamp, haptics_timestamp, record: the HapticRecord; haptics: its (J, 1, 7) channels, None
    without a record), for `track_frames` and the outputs of `kinefuse.tracktools.demo.track_and_report`."""
    return [
        {
            "rgb": f.rgb,
            "depth": f.depth,
            "K": f.K,
            "T_cam_obj": f.T_cam_obj,
            "timestamp": f.timestamp,
            "haptics_timestamp": f.haptics_timestamp,
            "record": f.haptics,
            "haptics": None if f.haptics is None else f.haptics.as_channels()[:, None],
        }
        for f in source
    ]
