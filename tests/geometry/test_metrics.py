"""Pose metrics: units, symmetry handling, ADD vs ADD-S, and the AUC in percent."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from kinefuse.errors import InputError
from kinefuse.geometry.metrics import (
    add_auc,
    add_cm,
    add_or_adds_cm,
    adds_cm,
    angular_error_deg,
    position_error_cm,
)

quat = arrays(np.float64, 4, elements=st.floats(-1, 1, width=64)).filter(lambda q: np.linalg.norm(q) > 0.1)
vec3 = arrays(np.float64, 3, elements=st.floats(-0.5, 0.5, width=64))
POINTS = np.random.default_rng(0).uniform(-0.05, 0.05, size=(200, 3)) * [0.3, 0.3, 1.0]
AXIS = np.array([0.0, 0.0, 1.0])


def _T(q, t):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q).as_matrix()
    T[:3, 3] = t
    return T


def test_position_and_angle_units():
    A = np.eye(4)
    B = np.eye(4)
    B[:3, 3] = [0.03, 0.04, 0.0]  # 5 cm
    B[:3, :3] = Rotation.from_euler("x", 30, degrees=True).as_matrix()
    assert position_error_cm(A, B) == pytest.approx(5.0)
    assert angular_error_deg(A, B) == pytest.approx(30.0)
    assert isinstance(position_error_cm(A, B), float)
    batch = position_error_cm(np.stack([A, B]), np.stack([B, B]))
    assert batch.shape == (2,) and batch[1] == 0.0


def test_angular_error_matches_scipy():
    Ra, Rb = Rotation.random(100, random_state=1), Rotation.random(100, random_state=2)
    A = np.tile(np.eye(4), (100, 1, 1))
    B = A.copy()
    A[:, :3, :3], B[:, :3, :3] = Ra.as_matrix(), Rb.as_matrix()
    np.testing.assert_allclose(angular_error_deg(A, B), np.degrees((Ra.inv() * Rb).magnitude()), atol=1e-6)


@pytest.mark.slow
@given(quat, vec3)
def test_error_of_pose_with_itself_is_zero(q, t):
    T = _T(q, t)
    assert position_error_cm(T, T) == 0.0
    assert angular_error_deg(T, T) < 1e-5
    assert angular_error_deg(T, T, "axis", AXIS) < 1e-5
    assert add_cm(T, T, POINTS) == 0.0
    assert adds_cm(T, T, POINTS) == 0.0


@pytest.mark.slow
@given(quat, vec3, quat, vec3)
def test_adds_le_add_and_symmetric_angle_le_plain(q1, t1, q2, t2):
    A, B = _T(q1, t1), _T(q2, t2)
    assert adds_cm(A, B, POINTS) <= add_cm(A, B, POINTS) + 1e-9
    assert angular_error_deg(A, B, "axis", AXIS) <= angular_error_deg(A, B) + 1e-6


def test_symmetric_angle_is_min_over_the_symmetry_group():
    rng = np.random.default_rng(3)
    axis = np.array([0.2, -0.4, 1.0])
    a = axis / np.linalg.norm(axis)
    for _ in range(10):
        A = _T(rng.normal(size=4), [0, 0, 0])
        B = _T(rng.normal(size=4), [0, 0, 0])
        phis = np.linspace(-np.pi, np.pi, 7201)
        Bs = np.tile(B, (len(phis), 1, 1))
        Bs[:, :3, :3] = B[:3, :3] @ Rotation.from_rotvec(phis[:, None] * a).as_matrix()
        brute = angular_error_deg(np.tile(A, (len(phis), 1, 1)), Bs).min()
        assert angular_error_deg(A, B, "axis", axis) == pytest.approx(brute, abs=0.05)
    # A rotation about the symmetry axis costs nothing; a flip of the axis costs 180 degrees.
    spin = _T(Rotation.from_rotvec(1.3 * a).as_quat(), [0, 0, 0])
    assert angular_error_deg(np.eye(4), spin, "axis", axis) < 1e-6
    assert angular_error_deg(np.eye(4), spin) == pytest.approx(np.degrees(1.3))
    perp = np.cross(a, [1.0, 0, 0])
    flip = _T(Rotation.from_rotvec(np.pi * perp / np.linalg.norm(perp)).as_quat(), [0, 0, 0])
    assert angular_error_deg(np.eye(4), flip, "axis", axis) == pytest.approx(180.0)


def test_add_known_value_and_adds_for_a_symmetric_cylinder():
    T = np.eye(4)
    T[:3, 3] = [0.01, 0, 0]
    assert add_cm(np.eye(4), T, POINTS) == pytest.approx(1.0)  # 1 cm shift: every point moves 1 cm
    # Points on a dense ring: a spin about its axis is invisible to ADD-S but not to ADD.
    th = np.linspace(0, 2 * np.pi, 3600, endpoint=False)
    ring = np.stack([0.02 * np.cos(th), 0.02 * np.sin(th), np.zeros_like(th)], axis=1)
    spin = np.eye(4)
    spin[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    assert adds_cm(np.eye(4), spin, ring) < 1e-3
    assert add_cm(np.eye(4), spin, ring) == pytest.approx(100 * 0.02 * np.sqrt(2))
    assert add_or_adds_cm(np.eye(4), spin, ring, "axis") == adds_cm(np.eye(4), spin, ring)
    assert add_or_adds_cm(np.eye(4), spin, ring, "none") == add_cm(np.eye(4), spin, ring)


def test_auc_percent():
    assert add_auc(np.zeros(10)) == 100.0
    assert add_auc(np.full(10, 10.5)) == 0.0
    assert add_auc([np.inf, np.inf]) == 0.0
    # Half perfect, half failed: 50 percent. A uniform spread over [0, 10] cm gives about 50 too.
    assert add_auc([0.0, 20.0]) == pytest.approx(50.0)
    assert add_auc(np.linspace(0, 10, 10001)) == pytest.approx(50.0, abs=0.1)
    # Monotone: larger errors never increase the AUC.
    e = np.random.default_rng(4).uniform(0, 12, 50)
    assert add_auc(e * 1.1) <= add_auc(e)
    with pytest.raises(InputError):
        add_auc([])
    with pytest.raises(InputError):
        add_auc([1.0, np.nan])
    with pytest.raises(InputError):
        add_auc([1.0], step_cm=0.3)


def test_bad_input_raises():
    with pytest.raises(InputError, match="T_est must have shape"):
        position_error_cm(np.eye(3), np.eye(4))
    with pytest.raises(InputError, match="same shape"):
        add_cm(np.eye(4), np.stack([np.eye(4)] * 2), POINTS)
    with pytest.raises(InputError, match="model_points_m"):
        adds_cm(np.eye(4), np.eye(4), POINTS[:, :2])
    with pytest.raises(InputError, match="axis"):
        angular_error_deg(np.eye(4), np.eye(4), "axis")
    with pytest.raises(InputError, match="symmetry"):
        add_or_adds_cm(np.eye(4), np.eye(4), POINTS, "mirror")
