"""The streaming tracker for robot programs: `Tracker.reset(T)`, `Tracker.update(rgb, depth, haptics, t)`;
frames from any `Source` (files or live, `kinefuse.track.source`) via `track_source`."""

from kinefuse.track.inputs import HapticRecord, HapticStreamWarning, TrackerInputError
from kinefuse.track.pretrained import available, pretrained
from kinefuse.track.source import Frame, Source, open_source, track_source
from kinefuse.track.tracker import Tracker, TrackResult

__all__ = [
    "Frame",
    "HapticRecord",
    "HapticStreamWarning",
    "Source",
    "TrackResult",
    "Tracker",
    "TrackerInputError",
    "available",
    "pretrained",
    "open_source",
    "track_source",
]
