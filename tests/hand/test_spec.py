"""HandSpec of the KineFuse hand and of the three-fingered test hand."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import yourdfpy

from kinefuse.errors import InputError
from kinefuse.hand import KINEFUSE_HAND_URDF, PAIR_FEATURE_NAMES, TRI_HAND_URDF, load_hand
from kinefuse.hand.constants import PALM_GRASP_AXIS


def test_kinefuse_hand_layout(hand):
    assert hand.name == "kinefuse_hand"
    assert hand.palm_link == "palm"
    assert hand.finger_names == ("index", "middle", "ring", "thumb")
    assert (hand.n_fingers, hand.n_joints, hand.joints_per_finger) == (4, 16, (4, 4, 4, 4))
    assert hand.joint_names[:4] == tuple(f"index_joint_{k}" for k in range(4))
    np.testing.assert_array_equal(hand.joint_finger, np.repeat(np.arange(4), 4))
    np.testing.assert_array_equal(hand.joint_index_in_finger, np.tile(np.arange(4), 4))
    assert [f.tip_link for f in hand.fingers] == ["index_tip", "middle_tip", "ring_tip", "thumb_tip"]
    assert [f.base_link for f in hand.fingers] == [
        "index_link_0",
        "middle_link_0",
        "ring_link_0",
        "thumb_link_0",
    ]
    assert all(f.tip_radius == pytest.approx(0.012) for f in hand.fingers)


def test_kinefuse_hand_sensing(hand):
    # exactly one F/T joint per finger, at the distal joint; contact on the joint above each tip
    assert hand.ft_mask.sum() == 4
    for f in range(4):
        in_finger = hand.joint_finger == f
        assert hand.ft_mask[in_finger].tolist() == [False, False, False, True]
        assert hand.contact_mask[in_finger].tolist() == [False, False, False, True]
        assert hand.fingers[f].ft_joints == (hand.fingers[f].joints[-1],)
        assert hand.fingers[f].contact


def test_kinefuse_hand_limits(hand):
    finger = np.array([[-0.47, 0.47], [-0.196, 1.61], [-0.174, 1.709], [-0.227, 1.618]])
    thumb = np.array([[0.263, 1.396], [-0.105, 1.163], [-0.189, 1.644], [-0.162, 1.719]])
    expected = np.concatenate([finger, finger, finger, thumb])
    np.testing.assert_allclose(np.stack([hand.lower, hand.upper], -1), expected)
    assert np.all(np.isfinite(hand.effort_limit)) and np.all(hand.velocity_limit > 0)


def test_finger_dimensions_from_fk(hand):
    # link lengths are joint-to-joint distances, the same at any configuration
    q = hand.sample_q(3, seed=1)
    T = hand.fk(q)
    for name in ("index", "middle", "ring"):
        chain = [f"{name}_link_{k}" for k in range(4)] + [f"{name}_tip"]
        lengths = [
            np.linalg.norm(T[b][:, :3, 3] - T[a][:, :3, 3], axis=-1)
            for a, b in zip(chain[:-1], chain[1:], strict=True)
        ]
        np.testing.assert_allclose(
            np.stack(lengths, -1), np.tile([0.0164, 0.054, 0.0384, 0.0267], (3, 1)), atol=1e-3
        )
    bases = np.stack([T[f"{n}_link_0"][0, :3, 3] for n in ("index", "middle", "ring")])
    np.testing.assert_allclose(np.linalg.norm(np.diff(bases, axis=0), axis=-1), [0.0435, 0.0435], atol=1e-3)


def test_grasp_side(hand):
    # flexing the fingers moves the tips toward +x (grasp side); the opposed thumb comes out on +x too
    q = hand.q_mid.copy()
    q[[0, 4, 8]] = 0.0
    q_open, q_closed = q.copy(), q.copy()
    q_open[[1, 2, 3, 5, 6, 7, 9, 10, 11]] = 0.0
    q_closed[[1, 2, 3, 5, 6, 7, 9, 10, 11]] = 0.6
    grasp = np.asarray(PALM_GRASP_AXIS)
    tips_open, tips_closed = hand.tip_positions(np.stack([q_open, q_closed]))
    assert np.all((tips_closed[:3] - tips_open[:3]) @ grasp > 0.02)
    q_thumb = hand.lower.copy()
    q_thumb[12], q_thumb[13:16] = hand.upper[12], 0.0  # thumb rotated into opposition, straight
    assert hand.tip_positions(q_thumb)[3] @ grasp > 0.1


def test_fk_matches_yourdfpy_and_batches(hand):
    q = hand.sample_q(6, seed=3).reshape(2, 3, 16)
    T = hand.fk(q)
    assert set(T) == set(hand.link_names) and T["index_tip"].shape == (2, 3, 4, 4)
    np.testing.assert_allclose(T["palm"], np.broadcast_to(np.eye(4), (2, 3, 4, 4)))
    urdf = yourdfpy.URDF.load(str(hand.urdf_path), load_meshes=False)
    for b in range(3):
        urdf.update_cfg(dict(zip(hand.joint_names, q[1, b], strict=True)))
        for link in hand.link_names:
            np.testing.assert_allclose(T[link][1, b], urdf.get_transform(link, "palm"), atol=1e-12)
    tips = hand.tip_positions(q)
    assert tips.shape == (2, 3, 4, 3)
    np.testing.assert_allclose(tips[..., 0, :], T["index_tip"][..., :3, 3])


def test_fk_torch_keeps_dtype_and_gradients(hand):
    q = torch.tensor(hand.sample_q(4, seed=5), dtype=torch.float32, requires_grad=True)
    tips = hand.tip_positions(q)
    assert tips.dtype == torch.float32 and tips.shape == (4, 4, 3)
    np.testing.assert_allclose(
        tips.detach().numpy(), hand.tip_positions(q.detach().double().numpy()), atol=1e-5
    )
    tips.sum().backward()
    assert q.grad is not None and torch.isfinite(q.grad).all() and q.grad.abs().sum() > 0


@pytest.mark.parametrize("bad", [np.zeros(15), np.full(16, np.nan), np.float64(0.0)])
def test_fk_rejects_bad_q(hand, bad):
    with pytest.raises(InputError, match="q"):
        hand.fk(bad)
    with pytest.raises(InputError, match="q"):
        hand.kinematics.fk_numpy(bad)


def test_fk_numpy_agrees_with_fk(hand):
    q = hand.sample_q(6, seed=4).reshape(2, 3, 16)
    fast = hand.kinematics.fk_numpy(q)
    assert fast.shape == (2, 3, len(hand.link_names), 4, 4) and fast.dtype == np.float64
    np.testing.assert_allclose(fast, hand.kinematics.fk(q), rtol=0, atol=1e-14)
    np.testing.assert_allclose(
        hand.tip_positions(q[0, 1], fast=True), hand.tip_positions(q[0, 1]), atol=1e-14
    )


def test_pair_features_kinefuse_hand(hand):
    pf = hand.pair_features
    assert pf.shape == (4, 4, len(PAIR_FEATURE_NAMES)) and pf.dtype == np.float32
    assert hand.pair_feature_names == PAIR_FEATURE_NAMES
    assert np.all(np.isfinite(pf))
    np.testing.assert_array_equal(pf, pf.transpose(1, 0, 2))  # every feature is symmetric
    col = {n: k for k, n in enumerate(PAIR_FEATURE_NAMES)}
    index, middle, ring, thumb = 0, 1, 2, 3
    np.testing.assert_array_equal(pf[..., col["self"]], np.eye(4))
    # the three required pairs are told apart
    pairs = [pf[thumb, index], pf[index, middle], pf[index, ring]]
    for a in range(3):
        for b in range(a + 1, 3):
            assert not np.allclose(pairs[a], pairs[b])
    # the thumb opposes the fingers; the fingers are parallel
    assert pf[thumb, index, col["opposition"]] > 0.2
    assert pf[index, middle, col["opposition"]] == pytest.approx(-1.0, abs=1e-3)
    assert pf[index, middle, col["adjacent"]] == 1 and pf[index, ring, col["adjacent"]] == 0
    assert pf[thumb, index, col["adjacent"]] == 1 and pf[thumb, ring, col["adjacent"]] == 0
    assert pf[index, middle, col["base_distance_m"]] == pytest.approx(0.0435, abs=1e-4)
    assert pf[index, ring, col["base_distance_m"]] == pytest.approx(0.087, abs=1e-4)
    assert np.all(pf[..., col["hop_distance"]] == 2 * (1 - np.eye(4)))


def test_opposition_comes_from_geometry_not_names(write):
    # rename the thumb: same geometry, same features
    text = KINEFUSE_HAND_URDF.read_text().replace("thumb", "digit4")
    urdf = write("renamed.urdf", text)
    renamed = load_hand(urdf)
    np.testing.assert_allclose(renamed.pair_features, load_hand().pair_features)


def test_tri_hand():
    tri = load_hand(TRI_HAND_URDF)
    assert (tri.n_fingers, tri.n_joints, tri.joints_per_finger) == (3, 9, (3, 3, 3))
    assert tri.finger_names == ("f0", "f1", "f2")
    assert tri.ft_mask.tolist() == [False, False, True] * 2 + [False] * 3
    assert tri.contact_mask.tolist() == [False, False, True] * 2 + [False] * 3
    pf = tri.pair_features
    assert pf.shape == (3, 3, len(PAIR_FEATURE_NAMES)) and np.all(np.isfinite(pf))
    col = {n: k for k, n in enumerate(PAIR_FEATURE_NAMES)}
    # three fingers 120 degrees apart, all closing toward the axis: every pair alike, all adjacent
    off = ~np.eye(3, dtype=bool)
    np.testing.assert_allclose(pf[..., col["base_distance_m"]][off], 0.04 * np.sqrt(3), atol=1e-6)
    assert np.all(pf[..., col["adjacent"]][off] == 1)
    np.testing.assert_allclose(pf[..., col["opposition"]][off], pf[0, 1, col["opposition"]], atol=1e-6)
    assert pf[0, 1, col["opposition"]] > -0.9  # not parallel
    assert tri.tip_positions(tri.sample_q(7, seed=0)).shape == (7, 3, 3)
    assert tri.fingers[0].tip_radius == pytest.approx(0.01)


def test_inferred_layout_without_sensing_file(write, tiny):
    urdf = write("two.urdf", tiny.robot(tiny.finger("a", 0.02), tiny.finger("b", -0.02)))
    spec = load_hand(urdf)
    assert spec.sensing_path is None
    assert spec.finger_names == ("a_tip", "b_tip") and spec.joint_names == ("a_j0", "a_j1", "b_j0", "b_j1")
    assert spec.contact_mask.tolist() == [False, True, False, True] and not spec.ft_mask.any()
    assert spec.pair_features.shape == (2, 2, len(PAIR_FEATURE_NAMES))


def test_sensing_order_and_tip_on_chain(write, tiny):
    # fingers in the sensing file's order; a tip may be a link on the chain rather than the leaf
    urdf = write("two.urdf", tiny.robot(tiny.finger("a", 0.02), tiny.finger("b", -0.02)))
    sensing = {
        "schema": "kinefuse.hand.sensing/1",
        "fingers": [
            {"name": "second", "tip_link": "b_l1", "ft_joints": ["b_j0"], "tip_radius_m": 0.008},
            {"name": "first", "tip_link": "a_tip", "contact": False},
        ],
    }
    spec = load_hand(urdf, write("layout.json", sensing))
    assert spec.finger_names == ("second", "first") and spec.joint_names == ("b_j0", "b_j1", "a_j0", "a_j1")
    assert spec.ft_mask.tolist() == [True, False, False, False]
    assert spec.contact_mask.tolist() == [False, True, False, False]
    assert spec.fingers[0].tip_radius == pytest.approx(0.008)


def test_mimic_joint_and_palm_below_root(write, tiny):
    # a mount link above the palm (fixed joint) and a mimic joint: fk stays in the palm frame, as yourdfpy's
    text = tiny.robot(tiny.finger("a", 0.02), tiny.finger("b", -0.02))
    text = text.replace(
        '<joint name="b_j1" type="revolute">',
        '<joint name="b_j1" type="revolute"><mimic joint="b_j0" multiplier="0.5"/>',
    )
    mount = (
        '<link name="mount"/><joint name="mount_palm" type="fixed"><parent link="mount"/><child link="palm"/>'
        '<origin xyz="0.1 0.2 0.3" rpy="0.3 0.2 0.1"/></joint>'
    )
    text = text.replace("</robot>", mount + "</robot>")
    layout = {
        "schema": "kinefuse.hand.sensing/1",
        "palm_link": "palm",
        "fingers": [{"tip_link": "a_tip"}, {"tip_link": "b_tip"}],
    }
    spec = load_hand(write("mimic.urdf", text), write("mimic.json", layout))
    assert spec.joint_names == ("a_j0", "a_j1", "b_j0") and spec.joints_per_finger == (2, 1)
    q = spec.sample_q(2, seed=0)
    T = spec.fk(q)
    np.testing.assert_allclose(T["palm"], np.broadcast_to(np.eye(4), (2, 4, 4)), atol=1e-12)
    urdf = yourdfpy.URDF.load(str(spec.urdf_path), load_meshes=False)
    for b in range(2):
        urdf.update_cfg(dict(zip(spec.joint_names, q[b], strict=True)))
        for link in spec.link_names:
            np.testing.assert_allclose(T[link][b], urdf.get_transform(link, "palm"), atol=1e-12)
