"""Test-wide settings: headless rendering and a fixed hypothesis profile."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

from hypothesis import settings  # noqa: E402

settings.register_profile("ci", max_examples=50, deadline=None, derandomize=True)
settings.load_profile("ci")


import pytest  # noqa: E402


@pytest.fixture(scope="session")
def doc_commands():
    """`commands(page, heading)`: the lines of the ```bash blocks in one `## heading` section of docs/page, so
    a test can run a docs page's steps exactly as written."""
    import re
    from pathlib import Path

    def commands(page: str, heading: str) -> list[str]:
        text = (Path(__file__).resolve().parents[1] / "docs" / page).read_text()
        section = text.split(f"## {heading}", 1)[1].split("\n## ", 1)[0]
        blocks = re.findall(r"```bash\n(.*?)```", section, flags=re.S)
        return [line.strip() for block in blocks for line in block.splitlines() if line.strip()]

    return commands


@pytest.fixture(scope="session")
def write_format1():
    """`write_format1(path, arrays, attrs)`: an episode file as kinefuse wrote them before file format 2 (no
    checksums, the small arrays contiguous), to test that such files still load."""
    import h5py
    import numpy as np

    from kinefuse import schema as S

    def write(path, arrays, attrs) -> None:
        with h5py.File(path, "w", track_order=True) as f:
            for key, spec in S.ARRAY_SPECS.items():
                a = np.ascontiguousarray(arrays[key], dtype=spec.dtype)
                if spec.image:
                    f.create_dataset(
                        key, data=a, chunks=(1, *a.shape[1:]), compression="lzf", track_times=False
                    )
                else:
                    f.create_dataset(key, data=a, track_times=False)
            for name, value in attrs.items():
                f.attrs[name] = value

    return write


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    """A tiny simulated dataset (2 train, 1 val, 1 test episode; 8 frames, 96x72), made once per session."""
    from kinefuse.data.generate import generate

    out = tmp_path_factory.mktemp("tiny_data") / "ds"
    generate(
        out,
        episodes=2,
        frames=8,
        val_episodes=1,
        test_episodes=1,
        width=96,
        height=72,
        seed=3,
        progress=False,
    )
    return out


@pytest.fixture(scope="module")
def episode(tiny_data):
    """The tiny test episode's frames and its T_cam_palm (the tracker and tracker-tooling tests)."""
    from kinefuse.data.dataset import FrameDataset, episode_frames
    from kinefuse.data.io import EpisodeReader

    path = FrameDataset(tiny_data, split="test").episodes[0]["path"]
    with EpisodeReader(path) as r:
        palm = r.T_cam_palm
    return list(episode_frames(path)), palm


@pytest.fixture(scope="session")
def tiny_run(tiny_data, tmp_path_factory):
    """A KineFuse smoke-preset run trained for 2 steps on `tiny_data` (enough to exercise loading and use)."""
    out = tmp_path_factory.mktemp("tiny_run") / "kinefuse"
    train_tiny(tiny_data, out)
    return out


@pytest.fixture(scope="session")
def tiny_trainer():
    """`train_tiny`, for tests that need a tiny run of their own (another TrainConfig)."""
    return train_tiny


def train_tiny(data, out, **overrides) -> dict:
    """A KineFuse smoke-preset run of 2 steps of 4 pairs on `data` into `out` (TrainConfig fields in
    `overrides`); returns the training summary."""
    from kinefuse.train.trainer import TrainConfig, train

    kw = dict(
        encoder="kinefuse",
        preset="smoke",
        steps=2,
        batch_size=4,
        workers=0,
        val_every=10**6,
        val_frames=1,
        bf16=False,
    )
    return train(TrainConfig(data=str(data), out=str(out), **{**kw, **overrides}), progress=False)


@pytest.fixture(scope="session")
def tri_data(tmp_path_factory):
    """A tiny dataset of another hand than ours: the 3-finger test hand (`tri_hand.urdf`, 9 joints) with the
    pencil; 1 train, 1 val and 1 test episode of 4 frames, 64x48, made once per session."""
    from kinefuse.data.generate import generate
    from kinefuse.hand.constants import TRI_HAND_URDF

    out = tmp_path_factory.mktemp("tri_data") / "ds"
    generate(
        out,
        episodes=1,
        frames=4,
        val_episodes=1,
        test_episodes=1,
        width=64,
        height=48,
        seed=5,
        progress=False,
        hand_urdf=str(TRI_HAND_URDF),
    )
    return out
