"""Rotations against scipy, round trips, robustness near 0 and pi, dtypes, batch dims and gradients."""

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from kinefuse.errors import InputError
from kinefuse.geometry import (
    geodesic_angle,
    matrix_to_quat_wxyz,
    matrix_to_rot6d,
    quat_wxyz_to_matrix,
    random_rotation,
    rot6d_to_matrix,
    so3_exp,
    so3_log,
)

finite = st.floats(-1.0, 1.0, allow_nan=False, width=64)
quats = arrays(np.float64, 4, elements=finite).filter(lambda q: np.linalg.norm(q) > 0.1)
vec6 = arrays(np.float64, 6, elements=st.floats(-10, 10, width=64))


def _is_rotation(R, atol):
    R = np.asarray(R)
    eye = np.broadcast_to(np.eye(3), R.shape)
    orthonormal = np.allclose(np.swapaxes(R, -1, -2) @ R, eye, atol=atol)
    return orthonormal and np.allclose(np.linalg.det(R), 1, atol=atol)


def test_so3_exp_log_match_scipy():
    rng = np.random.default_rng(0)
    w = rng.normal(size=(200, 3))
    w *= (rng.uniform(0, np.pi - 1e-3, 200) / np.linalg.norm(w, axis=1))[:, None]
    R = so3_exp(w)
    assert isinstance(R, np.ndarray) and R.dtype == np.float64
    np.testing.assert_allclose(R, Rotation.from_rotvec(w).as_matrix(), atol=1e-9)
    np.testing.assert_allclose(so3_log(R), w, atol=1e-7)
    Rs = Rotation.random(200, random_state=1)
    np.testing.assert_allclose(so3_log(Rs.as_matrix()), Rs.as_rotvec(), atol=1e-6)


def test_so3_log_near_zero_and_pi():
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    for angle in (0.0, 1e-9, 1e-5, np.pi - 1e-7, np.pi - 1e-4):
        w = so3_log(Rotation.from_rotvec(angle * axis).as_matrix())
        assert np.isfinite(w).all()
        np.testing.assert_allclose(w, angle * axis, atol=1e-6)
    w = so3_log(Rotation.from_rotvec(np.pi * axis).as_matrix())  # sign of the axis is arbitrary at pi
    assert np.isclose(np.linalg.norm(w), np.pi) and np.isclose(abs(w @ axis), np.pi)


def test_quaternions_wxyz_vs_scipy_xyzw():
    Rs = Rotation.random(100, random_state=2)
    q_xyzw = Rs.as_quat()
    q_wxyz = np.concatenate([q_xyzw[:, 3:], q_xyzw[:, :3]], axis=1)
    np.testing.assert_allclose(quat_wxyz_to_matrix(q_wxyz), Rs.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(quat_wxyz_to_matrix(-3.0 * q_wxyz), Rs.as_matrix(), atol=1e-12)  # normalised
    q = matrix_to_quat_wxyz(Rs.as_matrix())
    assert (q[:, 0] >= 0).all()
    np.testing.assert_allclose(q, q_wxyz * np.sign(q_wxyz[:, :1]), atol=1e-9)
    # MuJoCo's 90 degrees about z: wxyz = (cos 45, 0, 0, sin 45)
    Rz = quat_wxyz_to_matrix(np.array([np.sqrt(0.5), 0, 0, np.sqrt(0.5)]))
    np.testing.assert_allclose(Rz, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    with pytest.raises(InputError):
        quat_wxyz_to_matrix(np.zeros(4))


def test_geodesic_angle_matches_scipy_over_full_range():
    A, B = Rotation.random(300, random_state=3), Rotation.random(300, random_state=4)
    ref = (A.inv() * B).magnitude()
    got = geodesic_angle(A.as_matrix(), B.as_matrix())
    np.testing.assert_allclose(got, ref, atol=1e-9)
    axis = np.array([[1.0, 2.0, 2.0]]) / 3.0
    for angle in (0.0, 1e-8, np.pi - 1e-8, np.pi):
        g = geodesic_angle(np.eye(3), Rotation.from_rotvec(angle * axis).as_matrix())
        assert 0.0 <= g[0] <= np.pi and abs(g[0] - angle) < 1e-7
    # Broadcasting a single rotation against a batch.
    assert geodesic_angle(np.eye(3), B.as_matrix()).shape == (300,)


@given(vec6)
def test_rot6d_gives_rotation_and_round_trips(x):
    R = rot6d_to_matrix(x)
    assert np.isfinite(R).all() and _is_rotation(R, 1e-9)
    np.testing.assert_allclose(rot6d_to_matrix(matrix_to_rot6d(R)), R, atol=1e-9)


def test_rot6d_convention_is_first_two_columns():
    R = Rotation.random(random_state=5).as_matrix()
    np.testing.assert_array_equal(matrix_to_rot6d(R), np.concatenate([R[:, 0], R[:, 1]]))
    x = np.array([2.0, 0, 0, 1.0, 3.0, 0])  # a1 along x, a2 in the xy plane -> identity
    np.testing.assert_allclose(rot6d_to_matrix(x), np.eye(3), atol=1e-12)


def test_rot6d_degenerate_input_is_still_a_rotation():
    for x in (np.zeros(6), np.array([1.0, 2, 3, 2, 4, 6]), np.array([0, 0, 1e-40, 0, 1, 0])):
        R = rot6d_to_matrix(x)
        assert _is_rotation(R, 1e-9)


@given(quats, st.floats(0.0, np.pi - 1e-3))
def test_so3_exp_log_inverse(q, angle):
    n = np.linalg.norm(q[:3])
    axis = q[:3] / n if n > 1e-6 else np.array([0, 0, 1.0])
    w = axis * angle
    np.testing.assert_allclose(so3_log(so3_exp(w)), w, atol=1e-7)


@given(quats)
def test_quat_round_trip(q):
    R = quat_wxyz_to_matrix(q)
    np.testing.assert_allclose(quat_wxyz_to_matrix(matrix_to_quat_wxyz(R)), R, atol=1e-9)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtypes_and_leading_dims(dtype):
    x = torch.randn(2, 3, 6, generator=torch.Generator().manual_seed(0), dtype=dtype)
    R = rot6d_to_matrix(x)
    assert R.shape == (2, 3, 3, 3) and R.dtype == dtype
    atol = 1e-5 if dtype == torch.float32 else 1e-12
    eye = torch.eye(3, dtype=dtype)
    assert torch.allclose(R.transpose(-1, -2) @ R, eye.expand_as(R), atol=atol)
    w = so3_log(R)
    assert w.shape == (2, 3, 3) and w.dtype == dtype
    assert torch.allclose(so3_exp(w), R, atol=10 * atol)
    q = matrix_to_quat_wxyz(R)
    assert q.shape == (2, 3, 4) and q.dtype == dtype
    assert torch.allclose(quat_wxyz_to_matrix(q), R, atol=10 * atol)
    ang = geodesic_angle(R, R)
    assert ang.shape == (2, 3) and ang.dtype == dtype and float(ang.max()) < 1e-3
    np_R = rot6d_to_matrix(x.numpy())
    assert isinstance(np_R, np.ndarray) and np_R.dtype == x.numpy().dtype


def test_gradients():
    g = torch.Generator().manual_seed(1)
    x = torch.randn(2, 6, dtype=torch.float64, generator=g, requires_grad=True)
    assert torch.autograd.gradcheck(rot6d_to_matrix, (x,))
    w = torch.randn(2, 3, dtype=torch.float64, generator=g, requires_grad=True)
    assert torch.autograd.gradcheck(so3_exp, (w,))
    # Finite gradients at the identity for the angle (used in losses).
    R = torch.eye(3, dtype=torch.float64).requires_grad_(True)
    geodesic_angle(R, torch.eye(3, dtype=torch.float64)).backward()
    assert torch.isfinite(R.grad).all()


def test_random_rotation_is_seeded_and_uniform():
    R1, R2 = random_rotation(2000, 7), random_rotation(2000, 7)
    assert torch.equal(R1, R2) and R1.shape == (2000, 3, 3)
    assert _is_rotation(R1.numpy(), 1e-9)
    # Haar measure: E[R] = 0 and the rotation angle has density (1 - cos t) / pi, mean pi/2 + 2/pi.
    assert float(R1.mean(0).abs().max()) < 0.05
    ang = geodesic_angle(torch.eye(3, dtype=torch.float64), R1)
    assert abs(float(ang.mean()) - (np.pi / 2 + 2 / np.pi)) < 0.05


def test_bad_shapes_raise():
    with pytest.raises(InputError, match="x must have shape ...x6"):
        rot6d_to_matrix(np.zeros((3, 5)))
    with pytest.raises(InputError):
        so3_log(np.zeros((4, 4)))
    with pytest.raises(InputError):
        geodesic_angle(np.eye(3), np.zeros(3))
