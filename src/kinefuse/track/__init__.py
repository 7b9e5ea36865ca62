"""The streaming tracker for robot programs: `Tracker.reset(T)`, `Tracker.update(rgb, depth, haptics, t)`."""

from kinefuse.track.inputs import HapticRecord, HapticStreamWarning, TrackerInputError
from kinefuse.track.pretrained import available, pretrained
from kinefuse.track.tracker import Tracker, TrackResult

__all__ = [
    "HapticRecord",
    "HapticStreamWarning",
    "TrackResult",
    "Tracker",
    "TrackerInputError",
    "available",
    "pretrained",
]
