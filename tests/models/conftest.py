"""Fixtures of the model tests: our hand, the 3-finger hand, a tool, smoke-preset models."""

import numpy as np
import pytest
import torch

from kinefuse.hand import TRI_HAND_URDF, load_hand
from kinefuse.objects import get_tool


@pytest.fixture(scope="session")
def hand():
    return load_hand()


@pytest.fixture(scope="session")
def tri_hand():
    return load_hand(TRI_HAND_URDF)


@pytest.fixture(scope="session")
def tool():
    return get_tool("pencil")


def make_inputs(model, batch: int = 3, seed: int = 0):
    """Random crops A, B (B,6,S,S), raw haptics (B,J,4,7) and hypotheses 40 cm in front of the camera."""
    g = torch.Generator().manual_seed(seed)
    cfg = model.cfg
    S = cfg.crop_px
    A = torch.rand(batch, 6, S, S, generator=g)
    B = torch.rand(batch, 6, S, S, generator=g)
    h = torch.randn(batch, cfg.n_joints, cfg.tau, cfg.n_channels, generator=g)
    T = torch.eye(4).repeat(batch, 1, 1)
    T[:, :3, 3] = torch.tensor([0.01, -0.02, 0.4])
    return A, B, h, T


def camera_K(size_px: int, f_px: float) -> np.ndarray:
    return np.array([[f_px, 0.0, (size_px - 1) / 2], [0.0, f_px, (size_px - 1) / 2], [0.0, 0.0, 1.0]])
