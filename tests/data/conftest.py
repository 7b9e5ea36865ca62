"""Fixtures for the data layer: small synthetic episodes with the schema's keys, shapes and dtypes.

These are for testing the I/O layer only (files, manifest, haptic tensors, dataset); episodes from the
simulator are tested end to end in test_generate.py.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from kinefuse import schema as S


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def make_fake_episode(
    seed: int = 0, T: int = 6, H: int = 12, W: int = 16, J: int = 16, occluded: bool = False
) -> tuple[dict, dict]:
    """A random episode (arrays, attrs) satisfying the schema; F/T and contact on each finger's last joint."""
    rng = np.random.default_rng(seed)
    ft = np.zeros((T, J), np.uint8)
    ft[:, 3::4] = 1
    force = rng.normal(size=(T, J, 3)) * ft[..., None]
    T_cam_obj = np.tile(np.eye(4), (T, 1, 1))
    for t in range(T):
        T_cam_obj[t, :3, :3] = _rotation(rng)
        T_cam_obj[t, :3, 3] = [0.01 * t, 0.0, 0.3]
    T_cam_palm = np.eye(4)
    T_cam_palm[:3, 3] = [0.0, 0.05, 0.3]
    arrays = {
        S.RGB: rng.integers(0, 256, size=(T, H, W, 3), dtype=np.uint8),
        S.DEPTH: rng.uniform(0.0, 1.0, size=(T, H, W)).astype(np.float32),
        S.MASK: rng.integers(0, 2, size=(T, H, W), dtype=np.uint8),
        S.VISIBLE_FRACTION: rng.uniform(0, 1, size=T).astype(np.float32),
        S.T_CAM_OBJ: T_cam_obj,
        S.JOINT_POS: rng.normal(size=(T, J)),
        S.JOINT_VEL: rng.normal(size=(T, J)),
        S.CONTACT: (rng.uniform(size=(T, J)) > 0.5).astype(np.uint8) * ft,
        S.FORCE: force,
        S.FT_AVAILABLE: ft,
        S.TIMESTAMPS: np.arange(T) / 30.0,
        S.PENETRATION_M: rng.uniform(0, 1e-3, size=T).astype(np.float32),
        S.K: np.array([[20.0, 0.0, (W - 1) / 2], [0.0, 20.0, (H - 1) / 2], [0.0, 0.0, 1.0]]),
        S.T_CAM_PALM: T_cam_palm,
    }
    occ = [{"type": "box", "size": [0.02, 0.02, 0.02]}] if occluded else []
    attrs = {
        S.ATTR_HAND_NAME: "test_hand",
        S.ATTR_HAND_URDF_SHA256: "0" * 64,
        S.ATTR_OBJECT_NAME: "pencil",
        S.ATTR_OCCLUDERS: json.dumps(occ),
        S.ATTR_SEED: int(seed),
        S.ATTR_GENERATOR_VERSION: S.GENERATOR_VERSION,
        S.ATTR_SCHEMA_VERSION: S.SCHEMA_VERSION,
        S.ATTR_FPS: 30.0,
        S.ATTR_DROPPED: 0,
        S.ATTR_JOINT_FINGER: json.dumps([j // 4 for j in range(J)]),
        S.ATTR_FINGER_NAMES: json.dumps([f"f{i}" for i in range(J // 4)]),
    }
    return arrays, attrs


@pytest.fixture
def fake_episode():
    return make_fake_episode


@pytest.fixture
def fake_dataset(tmp_path):
    """A folder with 3 train (1 occluded), 1 val and 1 test fake episodes and a manifest."""
    from kinefuse.data import io

    root = tmp_path / "ds"
    root.mkdir()
    plan = [
        ("train", 0, False),
        ("train", 1, False),
        ("train", 2, True),
        ("val", 0, False),
        ("test", 0, True),
    ]
    for k, (split, i, occ) in enumerate(plan):
        arrays, attrs = make_fake_episode(seed=100 + k, T=5 + k, occluded=occ)
        attrs.update({S.ATTR_SPLIT: split, S.ATTR_EPISODE_INDEX: i, S.ATTR_EPISODE_ID: f"{split}_{i:05d}"})
        io.write_episode(root / f"{split}_{i:05d}.h5", arrays, attrs)
    io.write_manifest(root, generate_args={"test": True})
    return root
