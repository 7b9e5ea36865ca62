"""The streaming tracker for robot programs: `Tracker.reset(T)`, `Tracker.update(rgb, depth, haptics, t)`;
frames from any `Source` (files or live, `kinefuse.track.source`) via `track_source`.

The runtime, module by module: `tracker` (the `Tracker`), `config` (its options, `TrackerConfig`), `inputs`
(every input checked), `step` (one refinement step), `register` (a pose without a start: registration and
recovery), `confidence` (the score and the calibration's numbers, tracking.json), `handcheck` (the estimate
against the fingertips), `status` (`StatusJudge`: ok / uncertain / lost), `contact` (the contact step),
`source` (frames from files or live), `pretrained` (the shipped checkpoints, in checkpoints/). The offline
tools around it (calibrate, measure, demo, bench, ...) are `kinefuse.tracktools`.
"""

from kinefuse.track.config import TrackerConfig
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
    "TrackerConfig",
    "TrackerInputError",
    "available",
    "pretrained",
    "open_source",
    "track_source",
]
