"""Fixtures of the tracker tests."""

import pytest

from kinefuse.data.dataset import FrameDataset, episode_frames
from kinefuse.data.io import EpisodeReader


@pytest.fixture(scope="module")
def episode(tiny_data):
    """The tiny test episode's frames and its T_cam_palm."""
    path = FrameDataset(tiny_data, split="test").episodes[0]["path"]
    with EpisodeReader(path) as r:
        palm = r.T_cam_palm
    return list(episode_frames(path)), palm
