"""The contact step (`kinefuse.track.contact`): touching fingertips put a blind estimate on the tool."""

import numpy as np
import pytest

from kinefuse.objects import resolve_tool
from kinefuse.track.contact import MAX_STEP_CM, blind_weight, contact_step, interpolate

R_TIP = 0.012


@pytest.fixture(scope="module")
def pinch():
    """The pencil at a pose in front of the camera and three fingertips touching it: a pinch from +-x at its
    middle and a support from +y 3 cm along the shaft (camera frame)."""
    tool = resolve_tool("pencil")
    s = tool.surface
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # long axis along camera x
    T[:3, 3] = (0.01, -0.02, 0.35)
    picks = []
    for z, n in ((0.0, (1, 0, 0)), (0.0, (-1, 0, 0)), (0.03, (0, 1, 0))):
        score = s.normals @ np.asarray(n, float) - 50.0 * np.abs(s.points[:, 2] - z)
        i = int(np.argmax(score))
        picks.append(s.points[i] + R_TIP * s.normals[i])
    centres = np.asarray(picks) @ T[:3, :3].T + T[:3, 3]
    return tool, T, centres, np.full(3, R_TIP)


def _offset(T, d_cam):
    out = T.copy()
    out[:3, 3] = out[:3, 3] + np.asarray(d_cam)
    return out


def test_truth_stays(pinch):
    tool, T, c, r = pinch
    out = contact_step(T, c, r, tool.surface, tool.length)
    assert np.linalg.norm(out[:3, 3] - T[:3, 3]) * 100 < 0.05


def test_offset_across_the_shaft_is_corrected(pinch):
    tool, T, c, r = pinch
    # 3 mm across the shaft (camera y and z are perpendicular to its axis, camera x)
    T0 = _offset(T, (0.0, 0.002, 0.002))
    out = contact_step(T0, c, r, tool.surface, tool.length)
    before = np.linalg.norm(T0[1:3, 3] - T[1:3, 3])
    after = np.linalg.norm(out[1:3, 3] - T[1:3, 3])
    assert after < 0.35 * before


def test_weight_scales_and_bounds_the_step(pinch):
    tool, T, c, r = pinch
    T0 = _offset(T, (0.0, 0.03, 0.0))  # 3 cm off: the step is bounded
    out = contact_step(T0, c, r, tool.surface, tool.length)
    assert np.linalg.norm(out[:3, 3] - T0[:3, 3]) * 100 <= MAX_STEP_CM + 1e-9
    np.testing.assert_array_equal(contact_step(T0, c, r, tool.surface, tool.length, weight=0.0), T0)
    half = contact_step(_offset(T, (0, 0.002, 0)), c, r, tool.surface, tool.length, weight=0.5)
    full = contact_step(_offset(T, (0, 0.002, 0)), c, r, tool.surface, tool.length, weight=1.0)
    assert np.linalg.norm(half[:3, 3] - T[:3, 3]) > np.linalg.norm(full[:3, 3] - T[:3, 3])


def test_blind_weight_and_interpolate():
    assert blind_weight(0.0) == 1.0 and blind_weight(None) == 1.0
    assert blind_weight(0.25) == pytest.approx(0.5) and blind_weight(0.9) == 0.0
    A, B = np.eye(4), np.eye(4)
    B[:3, 3] = (0.02, 0.0, 0.0)
    c, s = np.cos(0.4), np.sin(0.4)
    B[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    M = interpolate(A, B, 0.5)
    np.testing.assert_allclose(M[:3, 3], (0.01, 0, 0))
    np.testing.assert_allclose(np.arctan2(M[1, 0], M[0, 0]), 0.2)
    np.testing.assert_allclose(interpolate(A, B, 1.0), B, atol=1e-12)
