"""The haptic window the streaming Tracker builds from one HapticRecord per step equals, bit for bit, the
training tensor of the same frames (`FrameDataset`): two assemblies of the one layout of
`kinefuse.haptic_layout`."""

import numpy as np
import pytest

from kinefuse import schema as S
from kinefuse.data.dataset import FrameDataset
from kinefuse.data.io import read_episode
from kinefuse.models import make_model
from kinefuse.track import HapticRecord, Tracker
from kinefuse.track.config import TrackerConfig


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:tracking confidence")
def test_streaming_window_equals_training_tensor(tiny_data):
    frames = FrameDataset(tiny_data, split="train")
    model = make_model("kinefuse", "smoke")
    index, n_checked = 0, 0
    for rec in frames.episodes:
        arrays, _ = read_episode(rec["path"])
        tracker = Tracker(model, "pencil", None, arrays[S.K], config=TrackerConfig(recovery=False))
        assert tracker.history.tau == frames.tau
        for t in range(rec["frames"]):
            record = HapticRecord(  # what a hand driver sends: this step's raw readings
                arrays[S.JOINT_POS][t],
                arrays[S.JOINT_VEL][t],
                arrays[S.CONTACT][t],
                arrays[S.FORCE][t],
                arrays[S.FT_AVAILABLE][t],
            )
            window = tracker.history.push(record)
            training = frames[index]["haptics"].numpy()
            assert window.dtype == training.dtype == np.float32
            np.testing.assert_array_equal(window, training, err_msg=f"{rec['path'].name} frame {t}")
            index, n_checked = index + 1, n_checked + 1
    assert n_checked == len(frames) >= 16  # two 8-frame episodes, each with its padded start
    assert np.any(frames[len(frames) - 1]["haptics"].numpy() != 0)
