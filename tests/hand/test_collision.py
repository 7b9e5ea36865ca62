"""Points on the hand's collision geometry, for penetration losses."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kinefuse.errors import InputError
from kinefuse.hand.constants import PALM_HALF_EXTENTS_M


def test_collision_points_shape_seed_and_motion(hand):
    q = hand.sample_q(3, seed=2)
    pts = hand.collision_points(q, n_points=600, seed=0)
    assert pts.shape == (3, 600, 3) and np.all(np.isfinite(pts))
    np.testing.assert_array_equal(pts, hand.collision_points(q, n_points=600, seed=0))  # fixed seed
    assert not np.allclose(pts, hand.collision_points(q, n_points=600, seed=1))
    links = hand.collision_point_links(600, 0)
    assert len(links) == 600 and set(links) == set(hand.link_names)
    # palm points lie on the palm box surface and do not move with q
    on_palm = np.array([link == "palm" for link in links])
    palm_pts = pts[:, on_palm]
    np.testing.assert_allclose(palm_pts[0], palm_pts[1])
    half = np.asarray(PALM_HALF_EXTENTS_M)
    assert np.all(np.abs(palm_pts) <= half + 1e-9)
    assert np.allclose(np.max(np.abs(palm_pts[0]) / half, axis=-1), 1.0)
    # fingertip sphere points are one tip radius from the tip centre
    tips = hand.tip_positions(q)
    for f, finger in enumerate(hand.fingers):
        sel = np.array([link == finger.tip_link for link in links])
        dist = np.linalg.norm(pts[:, sel] - tips[:, f : f + 1], axis=-1)
        np.testing.assert_allclose(dist, finger.tip_radius, atol=1e-3)  # icosphere facets


def test_collision_points_torch(hand):
    q = torch.tensor(hand.sample_q(2, seed=4), dtype=torch.float32)
    pts = hand.collision_points(q, n_points=256)
    assert isinstance(pts, torch.Tensor) and pts.dtype == torch.float32 and pts.shape == (2, 256, 3)
    np.testing.assert_allclose(
        pts.numpy(), hand.collision_points(q.double().numpy(), n_points=256), atol=1e-5
    )


def test_collision_points_too_few(hand):
    with pytest.raises(InputError, match="n_points"):
        hand.collision_points(hand.q_mid, n_points=10)
