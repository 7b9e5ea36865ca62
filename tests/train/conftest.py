"""A tiny simulated dataset shared by the training tests (generated once per test session)."""

import pytest

from kinefuse.data.generate import generate


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("train_data") / "ds"
    generate(out, episodes=2, frames=8, val_episodes=1, width=96, height=72, seed=3, progress=False)
    return out
