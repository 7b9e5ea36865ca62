"""SE(3): inverse, composition, points, the egocentric update and its inverse, perturbation sampling."""

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from kinefuse.errors import InputError
from kinefuse.geometry import (
    egocentric_delta,
    egocentric_update,
    geodesic_angle,
    is_valid_se3,
    make_T,
    perturb_pose,
    random_rotation,
    se3_compose,
    se3_inverse,
    so3_exp,
    transform_points,
)

vec3 = arrays(np.float64, 3, elements=st.floats(-2.0, 2.0, width=64))
quat = arrays(np.float64, 4, elements=st.floats(-1, 1, width=64)).filter(lambda q: np.linalg.norm(q) > 0.1)


def _pose(q, t):
    return make_T(Rotation.from_quat(q).as_matrix(), t)


@given(quat, vec3)
def test_inverse_composes_to_identity(q, t):
    T = _pose(q, t)
    assert is_valid_se3(T)
    np.testing.assert_allclose(se3_compose(T, se3_inverse(T)), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(se3_compose(se3_inverse(T), T), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(se3_inverse(T), np.linalg.inv(T), atol=1e-12)


@pytest.mark.slow
@given(quat, vec3, quat, vec3)
def test_egocentric_delta_update_inverse(q1, t1, q2, t2):
    T_from, T_to = _pose(q1, t1), _pose(q2, t2)
    dt, dR = egocentric_delta(T_from, T_to)
    np.testing.assert_allclose(egocentric_update(T_from, dt, dR), T_to, atol=1e-12)


def test_egocentric_update_rotates_about_object_centre_in_camera_axes():
    T = make_T(np.eye(3), np.array([0.1, 0.0, 0.5]))
    dR = so3_exp(np.array([0.0, 0.0, np.pi / 2]))  # 90 deg about the camera z axis
    T2 = egocentric_update(T, np.array([0.0, 0.01, 0.0]), dR)
    np.testing.assert_allclose(T2[:3, 3], [0.1, 0.01, 0.5])  # the centre only moves by dt
    np.testing.assert_allclose(T2[:3, :3], dR @ T[:3, :3])
    # The object's +x axis, seen in the camera, now points along camera +y.
    np.testing.assert_allclose(T2[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_transform_points_batched_and_against_numpy():
    rng = np.random.default_rng(0)
    R = Rotation.random(6, random_state=0).as_matrix().reshape(2, 3, 3, 3)
    t = rng.normal(size=(2, 3, 3))
    T = make_T(R, t)
    p = rng.normal(size=(2, 3, 5, 3))
    got = transform_points(T, p)
    ref = np.einsum("abij,abnj->abni", R, p) + t[:, :, None]
    np.testing.assert_allclose(got, ref, atol=1e-12)
    # One pose applied to many point sets broadcasts.
    assert transform_points(T[0, 0], p).shape == (2, 3, 5, 3)
    with pytest.raises(InputError, match="p must have shape"):
        transform_points(T, rng.normal(size=(5, 4)))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtypes_leading_dims_and_torch_out(dtype):
    R = random_rotation((2, 3), 1, dtype=dtype)
    t = torch.randn(2, 3, 3, dtype=dtype, generator=torch.Generator().manual_seed(0))
    T = make_T(R, t)
    assert T.shape == (2, 3, 4, 4) and T.dtype == dtype and isinstance(T, torch.Tensor)
    atol = 1e-5 if dtype == torch.float32 else 1e-12
    eye = torch.eye(4, dtype=dtype).expand(2, 3, 4, 4)
    assert torch.allclose(se3_compose(T, se3_inverse(T)), eye, atol=atol)
    assert is_valid_se3(T, atol=1e-4).all() and is_valid_se3(T).shape == (2, 3)
    Tp = perturb_pose(T, generator=0)
    assert Tp.dtype == dtype and Tp.shape == T.shape


def test_gradcheck_egocentric_update_and_transform_points():
    g = torch.Generator().manual_seed(2)
    T = make_T(random_rotation(2, g), torch.randn(2, 3, dtype=torch.float64, generator=g))
    T.requires_grad_(True)
    dt = torch.randn(2, 3, dtype=torch.float64, generator=g, requires_grad=True)
    dR = random_rotation(2, g).requires_grad_(True)
    assert torch.autograd.gradcheck(egocentric_update, (T, dt, dR))
    p = torch.randn(2, 4, 3, dtype=torch.float64, generator=g, requires_grad=True)
    assert torch.autograd.gradcheck(transform_points, (T, p))


def test_perturb_pose_distribution_and_seed():
    T = make_T(random_rotation(4000, 3), torch.tensor([0.0, 0.0, 0.6], dtype=torch.float64).expand(4000, 3))
    Tp = perturb_pose(T, (1.0, 10.0), (0.002, 0.010), generator=11)
    assert torch.equal(Tp, perturb_pose(T, (1.0, 10.0), (0.002, 0.010), generator=11))
    dt, dR = egocentric_delta(T, Tp)
    ang = torch.rad2deg(geodesic_angle(torch.eye(3, dtype=torch.float64), dR))
    norm = torch.linalg.vector_norm(dt, dim=-1)
    assert ang.min() >= 1.0 - 1e-6 and ang.max() <= 10.0 + 1e-6
    assert norm.min() >= 0.002 - 1e-12 and norm.max() <= 0.010 + 1e-12
    assert abs(float(ang.mean()) - 5.5) < 0.2 and abs(float(norm.mean()) - 0.006) < 2e-4  # uniform
    assert float((dt / norm[:, None]).mean(0).abs().max()) < 0.05  # isotropic directions
    assert is_valid_se3(Tp).all()
    with pytest.raises(InputError):
        perturb_pose(T, (10.0, 1.0), (0.002, 0.01))


def test_is_valid_se3_rejects():
    T = np.eye(4)
    assert is_valid_se3(T)
    for bad in (np.diag([1.0, 1, -1, 1]), np.diag([2.0, 1, 1, 1])):
        assert not is_valid_se3(bad)
    T2 = np.eye(4)
    T2[3, 0] = 0.5
    assert not is_valid_se3(T2)
    T3 = np.eye(4)
    T3[0, 3] = np.nan
    assert not is_valid_se3(T3)


def test_bad_shapes_raise():
    with pytest.raises(InputError, match="R must have shape ...x3x3"):
        make_T(np.eye(4), np.zeros(3))
    with pytest.raises(InputError, match="leading dims"):
        make_T(np.broadcast_to(np.eye(3), (2, 3, 3)), np.zeros((3, 3)))
    with pytest.raises(InputError):
        egocentric_update(np.eye(4), np.zeros(2), np.eye(3))
