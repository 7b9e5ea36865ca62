"""Camera: projection round trip, crop windows vs cv2.warpAffine, and MuJoCo camera axes and intrinsics."""

import os

import cv2
import mujoco
import numpy as np
import pytest
import torch

from kinefuse.errors import InputError
from kinefuse.geometry import (
    R_CV_FROM_MJCAM,
    K_from_fovy,
    T_world_cam_from_mujoco,
    backproject,
    crop_intrinsics,
    crop_transform,
    fovy_from_fy,
    make_T,
    mujoco_quat_wxyz_to_matrix,
    project,
    se3_inverse,
    transform_points,
)

K = np.array([[600.0, 0.0, 319.5], [0.0, 610.0, 239.5], [0.0, 0.0, 1.0]])

MJCF = """
<mujoco>
  <visual><map znear="0.01" zfar="50"/></visual>
  <worldbody>
    <geom name="plane" type="box" size="5 5 0.01" euler="20 10 0"/>
    <camera name="cam" pos="0.3 -1.0 1.2" xyaxes="0.9 0.3 0 -0.2 0.5 0.9" fovy="50"/>
  </worldbody>
</mujoco>
"""


def test_project_backproject_round_trip():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.3, 2.0, size=(2, 6, 8))
    depth[0, 1, 2] = 0.0
    depth[1, 0, 0] = np.nan
    pts = backproject(K, depth)
    assert pts.shape == (2, 6, 8, 3)
    np.testing.assert_array_equal(pts[0, 1, 2], 0.0)  # invalid depth -> zero point
    np.testing.assert_array_equal(pts[1, 0, 0], 0.0)
    uv = project(K, pts.reshape(2, -1, 3)).reshape(2, 6, 8, 2)
    vv, uu = np.mgrid[0:6, 0:8]
    valid = depth > 0
    np.testing.assert_allclose(uv[..., 0][valid], np.broadcast_to(uu, depth.shape)[valid], atol=1e-9)
    np.testing.assert_allclose(uv[..., 1][valid], np.broadcast_to(vv, depth.shape)[valid], atol=1e-9)
    np.testing.assert_allclose(pts[..., 2][valid], depth[valid])


def test_project_matches_cv2_and_stays_finite():
    rng = np.random.default_rng(1)
    p = rng.uniform([-0.3, -0.3, 0.4], [0.3, 0.3, 1.5], size=(20, 3))
    ref, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), K, None)
    np.testing.assert_allclose(project(K, p), ref[:, 0], atol=1e-9)
    assert np.isfinite(project(K, np.zeros((1, 3)))).all()
    uv32 = project(torch.tensor(K, dtype=torch.float32), torch.tensor(p, dtype=torch.float32))
    assert uv32.dtype == torch.float32 and uv32.shape == (20, 2)


def test_crop_centre_maps_to_crop_centre_and_matches_warp_affine():
    c, r, out = np.array([300.25, 200.75]), 40.0, 32
    p = (np.linalg.inv(K) @ [310.0, 195.0, 1.0] * 0.8)[None]  # inside the window, off-centre
    Kc = crop_intrinsics(K, c, r, out)
    # A point projecting to the window centre lands at the crop centre.
    p_centre = np.linalg.inv(K) @ np.array([c[0], c[1], 1.0]) * 0.7
    np.testing.assert_allclose(project(Kc, p_centre[None])[0], [(out - 1) / 2] * 2, atol=1e-9)
    # A bright pixel blob at the projection of p, warped by cv2 with S, sits where K_crop projects p.
    img = np.zeros((480, 640), np.float32)
    uv = project(K, p)[0]
    yy, xx = np.mgrid[0:480, 0:640]
    img[:] = np.exp(-((xx - uv[0]) ** 2 + (yy - uv[1]) ** 2) / (2 * 6.0**2))
    S = crop_transform(c, r, out)
    crop = cv2.warpAffine(img, S[:2].astype(np.float64), (out, out), flags=cv2.INTER_LINEAR)
    cy, cx = np.mgrid[0:out, 0:out]
    centroid = np.array([(crop * cx).sum(), (crop * cy).sum()]) / crop.sum()
    np.testing.assert_allclose(centroid, project(Kc, p)[0], atol=0.05)
    # Batched, with per-window radius.
    Kb = crop_intrinsics(np.broadcast_to(K, (3, 3, 3)), np.tile(c, (3, 1)), np.array([10.0, 20.0, 40.0]), out)
    assert Kb.shape == (3, 3, 3)
    np.testing.assert_allclose(Kb[2], Kc)
    with pytest.raises(InputError):
        crop_intrinsics(K, c, -1.0, out)
    with pytest.raises(InputError):
        crop_intrinsics(K, c, r, 0)


def test_crop_intrinsics_keeps_float32():
    Kc = crop_intrinsics(torch.tensor(K, dtype=torch.float32), (320.0, 240.0), 50.0, 64)
    assert Kc.dtype == torch.float32


def test_fovy_and_K():
    Kf = K_from_fovy(45.0, 640, 480)
    assert Kf[0, 0] == Kf[1, 1] and Kf[0, 2] == 319.5 and Kf[1, 2] == 239.5
    assert np.isclose(fovy_from_fy(Kf[1, 1], 480), 45.0)
    with pytest.raises(InputError):
        K_from_fovy(0.0, 640, 480)


def _mj():
    model = mujoco.MjModel.from_xml_string(MJCF)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def test_mujoco_axes_point_ahead_hits_principal_point_and_up_is_smaller_v():
    model, data = _mj()
    assert R_CV_FROM_MJCAM.tolist() == [[1, 0, 0], [0, -1, 0], [0, 0, -1]]
    assert not R_CV_FROM_MJCAM.flags.writeable
    W, H = 64, 48
    Kf = K_from_fovy(model.cam_fovy[0], W, H)
    T_world_cam = T_world_cam_from_mujoco(data.cam_xpos[0], data.cam_xmat[0])
    np.testing.assert_allclose(T_world_cam, T_world_cam_from_mujoco(data.cam_xpos, data.cam_xmat)[0])
    R_world_mjcam = data.cam_xmat[0].reshape(3, 3)
    ahead = data.cam_xpos[0] + 1.5 * R_world_mjcam @ [0, 0, -1]  # MuJoCo cameras look along -z
    up = ahead + 0.1 * R_world_mjcam @ [0, 1, 0]  # MuJoCo camera +y is image up
    right = ahead + 0.1 * R_world_mjcam @ [1, 0, 0]
    p_cam = transform_points(se3_inverse(T_world_cam), np.stack([ahead, up, right]))
    assert p_cam[0, 2] > 0  # in front, OpenCV z forward
    uv = project(Kf, p_cam)
    np.testing.assert_allclose(uv[0], Kf[:2, 2], atol=1e-9)
    assert uv[1, 1] < uv[0, 1] and np.isclose(uv[1, 0], uv[0, 0])
    assert uv[2, 0] > uv[0, 0] and np.isclose(uv[2, 1], uv[0, 1])
    # The camera's wxyz quaternion from MuJoCo agrees with cam_xmat (body is the world here).
    np.testing.assert_allclose(mujoco_quat_wxyz_to_matrix(model.cam_quat[0]), R_world_mjcam, atol=1e-9)


def _renderer_or_skip(model, H, W):
    try:
        return mujoco.Renderer(model, H, W)
    except Exception as exc:  # no OpenGL context on this machine
        pytest.skip(f"MuJoCo renderer unavailable ({os.environ.get('MUJOCO_GL')}): {exc}")


def test_mujoco_render_depth_backprojects_onto_the_plane():
    """Our K (principal point (W-1)/2, (H-1)/2) and T_world_cam reproduce MuJoCo's own depth render."""
    model, data = _mj()
    W, H = 64, 48
    renderer = _renderer_or_skip(model, H, W)
    renderer.enable_depth_rendering()
    renderer.update_scene(data, camera="cam")
    depth = renderer.render().astype(np.float64)
    renderer.close()
    assert (depth > 0.5).all()
    pts_world = transform_points(
        T_world_cam_from_mujoco(data.cam_xpos[0], data.cam_xmat[0]),
        backproject(K_from_fovy(model.cam_fovy[0], W, H), depth).reshape(-1, 3),
    )
    T_world_plane = make_T(data.geom_xmat[0].reshape(3, 3), data.geom_xpos[0])
    height = transform_points(se3_inverse(T_world_plane), pts_world)[:, 2] - model.geom_size[0, 2]
    # Off by half a pixel (cx = W/2) this error is about 1.6 cm; with our convention it is float32 noise.
    assert np.abs(height).max() < 1e-4


def test_T_world_cam_shape_errors():
    with pytest.raises(InputError):
        T_world_cam_from_mujoco(np.zeros(3), np.zeros(8))
