"""simulate_episode: schema, determinism, haptics that depend on contact, the rotation and penetration
targets."""

import json

import numpy as np
import pytest

from kinefuse import schema as S
from kinefuse.geometry import geodesic_angle
from kinefuse.hand import load_hand
from kinefuse.sim import EpisodeConfig, simulate_episode

HAND = load_hand()
J = HAND.n_joints


@pytest.fixture(scope="module")
def short():
    cfg = EpisodeConfig(frames=10, render_scale=0.25, occluders="physical")
    return cfg, *simulate_episode(cfg, 11)


def test_keys_shapes_dtypes(short):
    cfg, a, attrs = short
    T, (W, H) = 10, cfg.image_size
    expect = {
        "rgb": ((T, H, W, 3), np.uint8),
        "depth": ((T, H, W), np.float32),
        "mask": ((T, H, W), np.uint8),
        "visible_fraction": ((T,), np.float32),
        "T_cam_obj": ((T, 4, 4), np.float64),
        "joint_pos": ((T, J), np.float64),
        "joint_vel": ((T, J), np.float64),
        "contact": ((T, J), np.uint8),
        "force": ((T, J, 3), np.float64),
        "ft_available": ((T, J), np.uint8),
        "timestamps": ((T,), np.float64),
        "penetration_m": ((T,), np.float32),
        "K": ((3, 3), np.float64),
        "T_cam_palm": ((4, 4), np.float64),
    }
    assert set(a) == set(expect)
    for k, (shape, dtype) in expect.items():
        assert a[k].shape == shape and a[k].dtype == dtype, k
        assert np.all(np.isfinite(a[k])), k
    dims: dict = {}
    for k in expect:
        S.validate_array(k, a[k], dims)  # the data engineer's schema accepts every array
    assert np.allclose(a["K"], [[153.75, 0, 79.5], [0, 153.75, 59.5], [0, 0, 1]])
    assert np.allclose(np.diff(a["timestamps"]), 1 / 30)
    for T_ in (*a["T_cam_obj"], a["T_cam_palm"]):
        R = T_[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
        assert np.array_equal(T_[3], [0, 0, 0, 1])
    assert 0.15 < a["T_cam_obj"][0, 2, 3] < 0.5  # tool in front of the camera, 25-40 cm away
    assert np.all((a["visible_fraction"] >= 0) & (a["visible_fraction"] <= 1))
    assert a["mask"].max() == 1 and set(np.unique(a["contact"])) <= {0, 1}
    assert np.array_equal(a["ft_available"], np.broadcast_to(HAND.ft_mask, (T, J)).astype(np.uint8))
    assert np.all(a["force"][:, ~HAND.ft_mask] == 0) and np.all(a["contact"][:, ~HAND.contact_mask] == 0)
    assert (a["depth"] == 0).any() and (a["depth"] > 0).mean() > 0.5
    json.dumps(attrs)
    assert attrs[S.ATTR_DROPPED] == 0 and len(attrs[S.ATTR_OCCLUDERS]) >= 1


def test_force_on_contact_frames(short):
    _, a, attrs = short
    sigma = attrs["ft_noise_std_N"]
    both = HAND.ft_mask & HAND.contact_mask
    on = a["contact"][:, both] == 1
    assert on.any()
    fnorm = np.linalg.norm(a["force"][:, both], axis=-1)
    assert (fnorm[on] > 5 * sigma).mean() > 0.5  # contact forces stand out of the sensor noise


@pytest.mark.slow
def test_same_seed_identical_arrays(short):
    cfg, a, _ = short
    b, _ = simulate_episode(cfg, 11)
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    c, _ = simulate_episode(cfg, 12)
    assert not np.array_equal(a["T_cam_obj"], c["T_cam_obj"])


@pytest.mark.slow
def test_long_episode_reorients_without_penetration():
    cfg = EpisodeConfig(frames=150, render_scale=0.1, depth_noise=False)
    a, attrs = simulate_episode(cfg, 0)
    assert attrs[S.ATTR_DROPPED] == 0 and len(a["timestamps"]) == 150
    R = a["T_cam_obj"][:, :3, :3]
    ang = np.degrees(geodesic_angle(R, np.broadcast_to(R[0], R.shape)))
    assert ang.max() >= 60.0
    trans = np.linalg.norm(a["T_cam_obj"][:, :3, 3] - a["T_cam_obj"][0, :3, 3], axis=1)
    assert trans.max() > 0.01
    assert a["penetration_m"].max() < 0.002
    assert a["contact"].any(axis=1).mean() > 0.5  # fingers stay on the tool
    # haptics genuinely move with the tool
    assert a["joint_pos"].std(axis=0).max() > 0.05


@pytest.mark.slow
def test_other_hand_urdf():
    from kinefuse.hand import TRI_HAND_URDF

    tri = load_hand(TRI_HAND_URDF)
    a, attrs = simulate_episode(EpisodeConfig(frames=45, render_scale=0.1, hand_urdf=str(TRI_HAND_URDF)), 1)
    assert attrs[S.ATTR_HAND_NAME] == tri.name and attrs[S.ATTR_DROPPED] == 0
    assert a["joint_pos"].shape == (45, tri.n_joints) and a["force"].shape == (45, tri.n_joints, 3)
    assert np.array_equal(a["ft_available"][0], tri.ft_mask.astype(np.uint8))
    assert a["contact"].any() and a["penetration_m"].max() < 0.002
