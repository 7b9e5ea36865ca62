"""kinefuse.geometry.rot3: the single-rotation numpy helpers agree with the batched torch functions."""

import numpy as np
import pytest

from kinefuse.errors import InputError
from kinefuse.geometry import matrix_to_quat_wxyz, quat_wxyz_to_matrix, rot3, so3_exp, so3_log


def test_norm3_is_numpy_norm_bitwise():
    rng = np.random.default_rng(0)
    for v in rng.normal(size=(200, 3)) * 10.0 ** rng.integers(-8, 8, size=(200, 1)):
        assert rot3.norm3(v) == float(np.linalg.norm(v))


def test_rotvec_round_trip_matches_so3():
    rng = np.random.default_rng(1)
    for w in rng.normal(size=(50, 3)):
        w = w / np.linalg.norm(w) * rng.uniform(0.0, np.pi - 1e-3)
        R = rot3.rotvec_to_matrix(w)
        np.testing.assert_allclose(R, so3_exp(w), atol=1e-12)
        np.testing.assert_allclose(rot3.matrix_to_rotvec(R), so3_log(R), atol=1e-9)
    np.testing.assert_array_equal(rot3.rotvec_to_matrix([0.0, 0.0, 0.0]), np.eye(3))


def test_quaternion_is_wxyz_up_to_sign():
    R = rot3.rotvec_to_matrix(np.array([0.3, -1.2, 0.5]))
    q = rot3.matrix_to_quat_wxyz(R)
    np.testing.assert_allclose(quat_wxyz_to_matrix(q), R, atol=1e-12)
    np.testing.assert_allclose(np.abs(q), np.abs(matrix_to_quat_wxyz(R)), atol=1e-12)


@pytest.mark.parametrize("d", [(0.0, 0.0, 1.0), (0.0, 0.0, -1.0), (1.0, 2.0, -0.5), (0.0, 1.0, 0.0)])
def test_z_alignment(d):
    d = np.asarray(d) / np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(quat_wxyz_to_matrix(rot3.quat_wxyz_from_z_to(d)) @ z, d, atol=1e-12)
    R = rot3.rotation_to_z(d)
    np.testing.assert_allclose(R @ d, z, atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_unit_rejects_zero_with_the_given_message():
    np.testing.assert_allclose(rot3.unit([3.0, 0.0, 4.0]), [0.6, 0.0, 0.8])
    with pytest.raises(InputError, match="scene: degenerate"):
        rot3.unit(np.zeros(3), "scene: degenerate")
