"""Hypothesis rendering and crops: geometry of the window, exact depth, observed/rendered agreement."""

import os

import numpy as np
import pytest
import torch
import trimesh

from kinefuse.errors import InputError
from kinefuse.geometry import project, transform_points
from kinefuse.models import crop_windows, make_crops, make_model
from kinefuse.models.render import HypothesisRenderer, get_renderer

from .conftest import camera_K

S = 32  # smoke crop


def _pose(R=None, t=(0.0, 0.0, 0.4)):
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = t
    return T


def _rot(axis, deg):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.radians(deg) * np.asarray(axis, dtype=float)).as_matrix()


SIDEWAYS = _rot([0, 1, 0], 90)  # object long axis (+z) along camera +x


def _raycast_depth(tool, T, K, size):
    mesh = tool.mesh.copy()
    mesh.apply_transform(T)
    v, u = np.mgrid[:size, :size]
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones((size, size))], -1).reshape(
        -1, 3
    )
    locs, idx, _ = mesh.ray.intersects_location(np.zeros_like(rays), rays, multiple_hits=False)
    gt = np.zeros(size * size)
    gt[idx] = locs[:, 2]
    return gt.reshape(size, size)


def test_render_matches_raycast_with_off_centre_intrinsics(tool):
    r = HypothesisRenderer(tool, S)
    T = _pose(_rot([1, 0.3, 0.2], 70), (0.01, -0.015, 0.35))
    f = S / (tool.diameter * 1.2 / 0.35)
    K = np.array([[f, 0.0, 12.3], [0.0, 1.15 * f, 19.6], [0.0, 0.0, 1.0]])
    rgb, depth = r.render(K, T)
    gt = _raycast_depth(tool, T, K, S)
    assert rgb.shape == (1, S, S, 3) and rgb.dtype == np.uint8 and depth.dtype == np.float32
    assert ((gt > 0) == (depth[0] > 0)).mean() > 0.995
    both = (gt > 0) & (depth[0] > 0)
    assert both.sum() > 20 and np.abs(gt - depth[0])[both].max() < 1e-4
    assert rgb[0][depth[0] == 0].max() == 0 and rgb[0][depth[0] > 0].mean() > 20
    r.close()


def test_window_radius_and_centre(tool):
    K = camera_K(480, 600.0)
    K[0, 2], K[1, 2] = 300.25, 250.75
    T = _pose(t=(0.03, -0.02, 0.5))
    center, radius, S_map, K_crop = crop_windows(K, T, tool.diameter, S)
    np.testing.assert_allclose(center[0], [300.25 + 600 * 0.06, 250.75 - 600 * 0.04])
    np.testing.assert_allclose(radius[0], 600.0 * tool.diameter * 1.2 / 2 / 0.5)
    # the hypothesis centre projects to the middle of the crop
    uv = project(K_crop, T[None, None, :3, 3])
    np.testing.assert_allclose(uv[0, 0], [(S - 1) / 2] * 2, atol=1e-9)
    with pytest.raises(InputError, match="T_hyp"):
        crop_windows(K, _pose(t=(0, 0, -0.1)), tool.diameter, S)


FLAT_FACE_TO_CAMERA = np.array(
    [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
)  # obj z -> cam x, y -> -z


def _centred_case(tool, R):
    K = camera_K(480, 600.0)
    K[0, 2], K[1, 2] = 301.0, 247.0
    T = _pose(R, (0.0, 0.0, 0.4))
    center, _, _, _ = crop_windows(K, T, tool.diameter, 64)
    np.testing.assert_allclose(center[0], [K[0, 2], K[1, 2]])  # window centre = principal point
    rgb = np.zeros((480, 640, 3), np.uint8)
    A, B, K_crop = make_crops(rgb, np.zeros((480, 640), np.float32), K, T, tool, 64)
    np.testing.assert_allclose(K_crop[0, :2, 2], [31.5, 31.5], atol=1e-4)  # principal point at the centre
    assert B.abs().max() == 0  # empty observation
    return np.nonzero((A[0, 3:].abs().sum(0) > 0).numpy())


def test_crop_of_an_end_on_object_is_centred(tool):
    ys, xs = _centred_case(tool, np.eye(3))
    assert len(xs) >= 4  # the pencil end-on is ~3 px across
    assert abs(xs.mean() - 31.5) < 1.0 and abs(ys.mean() - 31.5) < 1.0


@pytest.mark.parametrize("roll_deg", [0.0, 30.0, -65.0])
def test_crop_of_a_sideways_object_is_centred(tool, roll_deg):
    # lying across the optical axis, both ends at the same depth: the silhouette's extent is centred (to the
    # 1-2 px that the sharp tip loses between pixel centres)
    ys, xs = _centred_case(tool, _rot([0, 0, 1], roll_deg) @ SIDEWAYS)
    assert len(xs) > 40
    assert abs((xs.min() + xs.max()) / 2 - 31.5) <= 2.0 and abs((ys.min() + ys.max()) / 2 - 31.5) <= 2.0
    assert abs(xs.mean() - 31.5) < 4 and abs(ys.mean() - 31.5) < 4


def test_crop_depth_at_centre_is_distance_to_surface(tool):
    T = _pose(FLAT_FACE_TO_CAMERA, (0.0, 0.0, 0.4))
    r = get_renderer(tool, 64)
    _, _, _, K_crop = crop_windows(camera_K(480, 600.0), T, tool.diameter, 64)
    _, depth = r.render(K_crop, T)
    # the optical axis meets the pencil's flat side, half the across-flats width in front of its axis
    half_flats = tool.mesh.bounds[1, 1]
    surface_z = transform_points(T, np.array([[0.0, half_flats, 0.0]]))[0, 2]
    np.testing.assert_allclose(surface_z, 0.4 - half_flats)
    np.testing.assert_allclose(depth[0, 31:33, 31:33], surface_z, atol=2e-4)  # the 4 pixels at the centre
    # and the ray cast through the same pixels agrees with the rendered depth everywhere
    gt = _raycast_depth(tool, T, K_crop[0], 64)
    assert np.abs(gt - depth[0])[(gt > 0) & (depth[0] > 0)].max() < 1e-4


def _observation(tool, T_true, size=256, f=330.0):
    K = camera_K(size, f)
    r = HypothesisRenderer(tool, size)
    rgb, depth = r.render(K, T_true)
    r.close()
    return rgb[0], depth[0], K


def test_observed_crop_matches_rendered_crop_at_the_true_pose(tool):
    T_true = _pose(_rot([0.2, 1, 0.1], 80), (0.01, 0.005, 0.3))
    rgb, depth, K = _observation(tool, T_true)
    A, B, K_crop = make_crops(rgb, depth, K, T_true, tool, 64)
    assert A.shape == B.shape == (1, 6, 64, 64) and A.dtype == torch.float32 and K_crop.shape == (1, 3, 3)
    mA, mB = A[0, 3:].abs().sum(0) > 0, B[0, 3:].abs().sum(0) > 0
    assert mA.sum() > 50 and (mA == mB).float().mean() > 0.97
    both = mA & mB
    assert (A[0, 3:, both] - B[0, 3:, both]).abs().median() < 0.02  # normalised XYZ (units of the radius)
    assert (A[0, :3, both] - B[0, :3, both]).abs().median() < 0.05
    # XYZ of the rendered crop maps back onto the mesh surface
    pts = (A[0, 3:, mA].T.double().numpy() * tool.radius) @ T_true[:3, :3]
    _, dist, _ = trimesh.proximity.closest_point(tool.mesh, pts[::5])
    assert dist.max() < 1e-3
    assert A[0, 3:].norm(dim=0).max() <= 2.0


def test_observed_crop_follows_the_hypothesis_window(tool):
    T_true = _pose(SIDEWAYS, (0.0, 0.0, 0.3))
    rgb, depth, K = _observation(tool, T_true)
    T_hyp = T_true.copy()
    T_hyp[0, 3] += 0.02  # hypothesis 2 cm to the right: the observed object sits left of the crop centre
    _, B, K_crop = make_crops(rgb, depth, K, T_hyp, tool, 64)
    ys, xs = np.nonzero((B[0, 3:].abs().sum(0) > 0).numpy())
    uv = project(K_crop[0].double(), torch.as_tensor(T_true[None, :3, 3]))[0]
    assert abs(xs.mean() - float(uv[0])) < 2.0 and abs(ys.mean() - float(uv[1])) < 2.0
    assert xs.mean() < 31.5 - 5


def test_invalid_and_far_depth_give_zero_xyz(tool):
    T = _pose(SIDEWAYS)
    K = camera_K(128, 200.0)
    rgb = np.full((128, 128, 3), 200, np.uint8)
    depth = np.full((128, 128), 0.42, np.float32)
    depth[:, :64] = 0.0  # invalid on the left half
    depth[:, 100:] = 1.5  # far wall on the right
    _, B, _ = make_crops(rgb, depth, K, T, tool, S)
    K_c = crop_windows(K, T, tool.diameter, S)[3][0]
    u_img = (np.arange(S) - K_c[0, 2]) / K_c[0, 0] * K[0, 0] + K[0, 2]
    left, right, mid = u_img < 63, u_img > 101, (u_img > 65) & (u_img < 99)
    xyz = B[0, 3:]
    assert xyz[:, :, left].abs().max() == 0 and xyz[:, :, right].abs().max() == 0
    assert (xyz[2][:, mid].abs() > 0).all()
    torch.testing.assert_close(B[0, :3, :, mid], torch.full_like(B[0, :3, :, mid], 200 / 255))


def test_batched_crops_and_bad_inputs(tool):
    T = np.stack([_pose(SIDEWAYS, (x, 0.0, 0.4)) for x in (-0.02, 0.0, 0.02)])
    K = camera_K(128, 200.0)
    rgb = np.zeros((128, 128, 3), np.uint8)
    depth = np.zeros((128, 128), np.float32)
    A, B, K_crop = make_crops(rgb, depth, K, T, tool, S)
    assert A.shape == (3, 6, S, S) and K_crop.shape == (3, 3, 3)
    A1, _, _ = make_crops(rgb, depth, K, T[1], tool, S)
    torch.testing.assert_close(A1[0], A[1])
    A3, _, _ = make_crops(np.stack([rgb] * 3), np.stack([depth] * 3), K, T, tool, S)
    torch.testing.assert_close(A3, A)
    with pytest.raises(InputError, match="rgb"):
        make_crops(rgb.astype(np.float32), depth, K, T, tool, S)
    with pytest.raises(InputError, match="depth"):
        make_crops(rgb, depth[:10], K, T, tool, S)
    with pytest.raises(InputError, match="T_hyp"):
        make_crops(rgb, depth, K, _pose(t=(0, 0, 0)), tool, S)


class SpyRenderer:
    """Wraps a renderer and records the hypotheses it is asked to render."""

    def __init__(self, inner):
        self.inner, self.size_px, self.calls = inner, inner.size_px, []

    def render(self, K_crop, T):
        self.calls.append(np.array(T, dtype=np.float64))
        return self.inner.render(K_crop, T)


@pytest.mark.parametrize("encoder", ["kinefuse", "vonly"])
def test_second_iteration_renders_at_the_first_output(tool, hand, encoder):
    model = make_model(encoder, "smoke", hand)
    with torch.no_grad():  # make the update visible
        model.trans_out.weight.normal_(0, 1.0)
        model.rot_out.weight.normal_(0, 0.05)
    T_true = _pose(SIDEWAYS, (0.0, 0.0, 0.3))
    rgb, depth, K = _observation(tool, T_true, size=128, f=165.0)
    T_init = T_true.copy()
    T_init[:3, 3] += (0.005, -0.003, 0.004)
    spy = SpyRenderer(get_renderer(tool, S))
    h = np.random.default_rng(0).normal(size=(hand.n_joints, 4, 7)).astype(np.float32)
    poses = model.refine(rgb, depth, K, T_init, h, tool, iterations=2, renderer=spy)
    assert model.training  # mode restored
    assert len(poses) == 2 and all(p.shape == (4, 4) and p.dtype == np.float64 for p in poses)
    assert len(spy.calls) == 2
    np.testing.assert_allclose(spy.calls[0][0], T_init)
    np.testing.assert_allclose(spy.calls[1][0], poses[0])
    assert np.abs(poses[0] - T_init).max() > 1e-4 and np.abs(poses[1] - poses[0]).max() > 1e-5
    np.testing.assert_allclose(poses[1][:3, :3] @ poses[1][:3, :3].T, np.eye(3), atol=1e-9)


def test_refine_a_batch_of_hypotheses(tool, hand):
    model = make_model("finger_mlp", "smoke", hand)
    T_true = _pose(SIDEWAYS, (0.0, 0.0, 0.3))
    rgb, depth, K = _observation(tool, T_true, size=128, f=165.0)
    T0 = torch.as_tensor(np.stack([T_true, T_true]))
    T0[1, :3, 3] += 0.004
    h = torch.zeros(hand.n_joints, 4, 7)
    poses = model.refine(rgb, depth, K, T0, h, tool, iterations=3)
    assert len(poses) == 3 and poses[0].shape == (2, 4, 4) and isinstance(poses[0], torch.Tensor)
    one = model.refine(rgb, depth, K, T0[1].numpy(), h.numpy(), tool, iterations=1)[0]
    np.testing.assert_allclose(one, poses[0][1].numpy(), atol=1e-6)
    with pytest.raises(InputError, match="iterations"):
        model.refine(rgb, depth, K, T0, h, tool, iterations=0)
    with pytest.raises(InputError, match="haptics"):
        model.refine(rgb, depth, K, T0, None, tool)


def _render_in_child(tool):
    try:
        HypothesisRenderer(tool, 8)
    except RuntimeError as exc:
        return str(exc)
    return "rendered"


@pytest.mark.skipif(os.environ.get("MUJOCO_GL") != "egl", reason="the fork hazard is EGL's")
def test_forked_child_of_a_rendering_parent_fails_loudly(tool):
    import multiprocessing as mp

    get_renderer(tool, S).render(camera_K(S, 40.0), _pose())  # the parent has a live EGL display
    with mp.get_context("fork").Pool(1) as pool:
        msg = pool.apply_async(_render_in_child, (tool,)).get(timeout=30)
    assert "spawn" in msg


@pytest.mark.slow
def test_rendered_crop_matches_a_simulated_observation_at_the_true_pose(tool):
    """Contract with kinefuse.sim: same camera conventions, so A and B agree where the tool is visible."""
    import cv2

    from kinefuse.sim import EpisodeConfig, simulate_episode

    cfg = EpisodeConfig(tool="pencil", frames=1, occluders="none", width=320, height=240, depth_noise=False)
    arrays, _ = simulate_episode(cfg, seed=3)
    T, K = arrays["T_cam_obj"][0], arrays["K"]
    A, B, _ = make_crops(arrays["rgb"][0], arrays["depth"][0], K, T, tool, 64)
    S_map = crop_windows(K, T, tool.diameter, 64)[2][0]
    obj = torch.from_numpy(
        cv2.warpAffine(arrays["mask"][0], S_map[:2], (64, 64), flags=cv2.INTER_NEAREST) > 0
    )
    mA = A[0, 3:].abs().sum(0) > 0
    assert mA.sum() > 20 and (obj & mA).sum() >= 0.9 * obj.sum()
    assert (A[0, 3:, obj & mA] - B[0, 3:, obj & mA]).abs().median() < 0.01
