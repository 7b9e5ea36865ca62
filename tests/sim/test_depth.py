"""Depth sensor model: closed-form normals, noise level, range limits, holes, determinism."""

import numpy as np
import pytest

from kinefuse.errors import InputError
from kinefuse.geometry import K_from_fovy, fovy_from_fy
from kinefuse.sim import constants as C
from kinefuse.sim.depth import apply_depth_model, depth_edges, depth_noise_std_m, grazing_angle_deg

H, W = 120, 160
K = K_from_fovy(fovy_from_fy(C.FX_PX_AT_480 * H / 480, H), W, H)


def _plane(z0: float, slope: float) -> np.ndarray:
    """Depth of the plane z = z0 + slope * X seen by K (HxW, m)."""
    xn = (np.arange(W) - K[0, 2]) / K[0, 0]
    denom = 1.0 - slope * xn
    z = np.where(denom > 0.2, z0 / np.maximum(denom, 0.2), 0.0)  # 0 where the plane is behind / too far
    return np.broadcast_to(z, (H, W)).copy()


@pytest.mark.parametrize("slope", [0.0, 0.5, -1.5])
def test_grazing_angle_matches_plane_normal(slope):
    z = _plane(0.3, slope)
    ang = grazing_angle_deg(z, K)
    xn = (np.arange(W) - K[0, 2]) / K[0, 0]
    yn = (np.arange(H) - K[1, 2]) / K[1, 1]
    P = np.stack(np.broadcast_arrays(xn[None, :] * z, yn[:, None] * z, z), axis=-1)
    n = np.array([-slope, 0.0, 1.0]) / np.hypot(slope, 1.0)
    ref = np.degrees(np.arccos(np.abs(P @ n) / np.linalg.norm(P, axis=-1)))
    inner = (z > 0) & (np.roll(z, 1, 1) > 0) & (np.roll(z, -1, 1) > 0)
    inner[[0, -1], :] = inner[:, [0, -1]] = False
    assert np.abs(ang - ref)[inner].max() < 0.05


def test_noise_std_and_quantisation_at_30cm():
    z = np.full((H, W), 0.3)
    out = apply_depth_model(z, K, np.random.default_rng(0))
    valid = out > 0
    assert valid.mean() > 0.95  # a fronto-parallel plane: only speckle and border holes
    err = out[valid] - 0.3
    assert abs(err.std() - depth_noise_std_m(0.3)) < 0.15 * depth_noise_std_m(0.3)
    assert 0.001 <= depth_noise_std_m(0.3) <= 0.002
    q = out[valid] / C.DEPTH_QUANTUM_M
    assert np.allclose(q, np.round(q), atol=1e-3)
    assert out.dtype == np.float32


def test_range_limits_and_background_invalid():
    z = np.full((H, W), 0.3)
    z[:, :40] = 0.1  # closer than the minimum range
    z[:, 40:60] = 0.0  # no surface
    z[:, 60:80] = 3.5  # beyond the maximum range
    out = apply_depth_model(z, K, np.random.default_rng(1))
    assert np.all(out[:, :80] == 0)
    assert (out[:, 90:] > 0).mean() > 0.95


def test_grazing_and_edge_holes():
    z_steep = _plane(0.3, -8.0)  # ~83 deg incidence at the image centre: mostly holes
    steep = apply_depth_model(z_steep, K, np.random.default_rng(2))
    assert (steep[z_steep > 0] == 0).mean() > 0.5
    z = np.full((H, W), 0.5)
    z[40:80, 60:100] = 0.3  # a box in front: a depth edge around it
    edges = depth_edges(z)
    assert edges[40, 70] and edges[39, 70] and not edges[60, 80] and not edges[10, 10]
    out = apply_depth_model(z, K, np.random.default_rng(3))
    assert (out[edges] == 0).mean() > 0.4
    assert (out[~edges & (z > 0)] == 0).mean() < 0.05


def test_deterministic_and_validated():
    z = _plane(0.4, 0.7)
    a = apply_depth_model(z, K, np.random.default_rng(5))
    b = apply_depth_model(z, K, np.random.default_rng(5))
    assert np.array_equal(a, b)
    with pytest.raises(InputError, match="depth_m"):
        apply_depth_model(np.full((H, W), np.nan), K, np.random.default_rng(0))
    with pytest.raises(InputError, match="K"):
        apply_depth_model(z, np.eye(2), np.random.default_rng(0))
