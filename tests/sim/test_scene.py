"""Scene building for every tool, names resolved, depth against mj_ray, occluders, config validation."""

import json

import mujoco
import numpy as np
import pytest

from kinefuse.errors import InputError
from kinefuse.hand import load_hand
from kinefuse.objects import TOOL_NAMES, get_tool
from kinefuse.sim import MOTIONS, EpisodeConfig
from kinefuse.sim import constants as C
from kinefuse.sim.occluders import sample_occluders
from kinefuse.sim.render import SceneRenderer
from kinefuse.sim.scene import build_scene

HAND = load_hand()


def _scene(tool="pencil", seed=0, occluders="none", w=160, h=120):
    return build_scene(
        HAND,
        get_tool(tool),
        np.random.default_rng(seed),
        occluders=occluders,
        width=w,
        height=h,
        timestep_s=EpisodeConfig().timestep_s,
    )


@pytest.mark.parametrize("tool", TOOL_NAMES)
def test_scene_compiles_for_every_tool(tool):
    s = _scene(tool)
    m = s.model
    assert m.nu == HAND.n_joints
    assert m.opt.timestep == pytest.approx(1.0 / (30 * 17))
    assert m.vis.quality.shadowsize == 0 and m.vis.quality.offsamples == 0
    for j in HAND.joint_names:
        assert m.actuator(C.actuator(j)).id >= 0
        assert m.sensor(C.joint_pos_sensor(j)).dim[0] == 1
    for f in HAND.fingers:
        assert m.sensor(C.touch_sensor(f.name)).dim[0] == 1
    for j, ft in zip(HAND.joint_names, HAND.ft_mask, strict=True):
        assert (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, C.ft_sensor(j)) >= 0) == bool(ft)
    assert len(s.tool_collision_geoms) == len(get_tool(tool).convex_parts)
    assert m.geom_condim[s.tool_collision_geoms].min() >= 4
    assert m.body_weldid[m.body(HAND.palm_link).id] == 0  # palm welded to the world
    # start: no hand-tool or hand-palm contact
    d = mujoco.MjData(m)
    d.qpos[s.joint_qpos] = s.axes.q_start
    mujoco.mj_forward(m, d)
    assert d.ncon == 0
    # D435i-like intrinsics scaled to 160x120
    assert s.K[0, 0] == pytest.approx(615.0 / 4) and s.K[1, 1] == pytest.approx(615.0 / 4)
    assert s.K[0, 2] == pytest.approx(79.5) and s.K[1, 2] == pytest.approx(59.5)
    cam_dist = np.linalg.norm(
        np.array(s.randomisation["camera_pos_palm_m"])
        - (np.linalg.inv(s.T_world_palm) @ np.append(s.T_world_tool0[:3, 3], 1))[:3]
    )
    assert 0.2 < cam_dist < 0.45


def test_same_seed_same_scene_other_seed_differs():
    a, b, c = _scene(seed=3).randomisation, _scene(seed=3).randomisation, _scene(seed=4).randomisation
    assert a == b and a != c


@pytest.mark.slow
def test_clean_depth_matches_mj_ray():
    s = _scene(seed=1, occluders="physical")
    m = s.model
    d = mujoco.MjData(m)
    d.qpos[s.joint_qpos] = s.axes.q_start
    mujoco.mj_forward(m, d)
    with SceneRenderer(m, s.width, s.height, s.tool_visual_geoms) as r:
        frame = r.render(d)
    cam = m.camera(C.CAMERA).id
    R_world_mjcam = d.cam_xmat[cam].reshape(3, 3)
    pos = d.cam_xpos[cam].copy()
    rng = np.random.default_rng(0)
    Kinv = np.linalg.inv(s.K)
    geomgroup = np.zeros(6, np.uint8)
    geomgroup[list(C.RENDER_GROUPS)] = 1
    hits, checked = 0, 0
    for v, u in zip(rng.integers(0, s.height, 400), rng.integers(0, s.width, 400), strict=True):
        ray_cv = Kinv @ np.array([u, v, 1.0])  # z = 1 in the OpenCV camera frame
        ray_world = R_world_mjcam @ (np.diag([1.0, -1.0, -1.0]) @ ray_cv)
        geomid = np.array([-1], np.int32)
        dist = mujoco.mj_ray(m, d, pos, ray_world, geomgroup, 1, -1, geomid)  # distance in units of |ray|
        z_ray = dist if geomid[0] >= 0 else 0.0  # |ray_cv_z| = 1 so dist is the depth z
        z_img = float(frame.depth_m[v, u])
        if z_ray == 0.0 or z_img == 0.0:
            assert z_ray == 0.0 or z_ray > C.CAMERA_ZFAR_M or z_img == 0.0
            continue
        checked += 1
        hits += abs(z_img - z_ray) < 0.002
    assert checked > 50
    assert hits / checked > 0.97  # a few pixels sit exactly on silhouette edges
    # half-resolution silhouette -> visible fraction close to the full-resolution one
    opt = mujoco.MjvOption()
    opt.geomgroup[:] = 0
    opt.geomgroup[C.GROUP_TOOL_VISUAL] = 1
    with mujoco.Renderer(m, s.height, s.width) as ref:
        ref.update_scene(d, camera=C.CAMERA, scene_option=opt)
        ref.enable_segmentation_rendering()
        alone = np.isin(ref.render()[..., 0], s.tool_visual_geoms)
    assert alone.sum() > 100
    assert frame.visible_fraction == pytest.approx(
        (frame.mask.astype(bool) & alone).sum() / alone.sum(), abs=0.03
    )


def test_occluders_are_static_noncolliding_and_jsonable():
    s = _scene(seed=2, occluders="physical")
    m = s.model
    ids = [i for i in range(m.ngeom) if m.geom(i).name.startswith(C.OCCLUDER_PREFIX)]
    assert 1 <= len(ids) == len(s.occluders)
    for i in ids:
        assert m.geom_contype[i] == 0 and m.geom_conaffinity[i] == 0 and m.geom_bodyid[i] == 0
    desc = json.loads(json.dumps(s.randomisation["occluders"]))
    assert {o["kind"] for o in desc} <= {"box", "cylinder", "sphere"}
    a = sample_occluders(np.random.default_rng(7), np.zeros(3), np.array([0.0, 0.0, 0.3]))
    b = sample_occluders(np.random.default_rng(7), np.zeros(3), np.array([0.0, 0.0, 0.3]))
    assert [o.to_dict() for o in a] == [o.to_dict() for o in b]
    for o in a:  # between camera and target, in front of the target
        assert 0.0 < o.pos_world_m[2] < 0.3


def test_config_validation_and_registry():
    assert "guided" in MOTIONS and hasattr(MOTIONS["guided"], "reset") and hasattr(MOTIONS["guided"], "step")
    cfg = EpisodeConfig(render_scale=0.25)
    assert cfg.image_size == (160, 120) and cfg.substeps == 17
    for bad in (
        {"frames": 0},
        {"occluders": "foam"},
        {"motion": "teleport"},
        {"render_scale": 0.0},
        {"fps": -1},
        {"hand_urdf": "/no/such.urdf"},
        {"width": 3.5},
        {"depth_noise": 1},
    ):
        with pytest.raises(InputError, match="EpisodeConfig"):
            EpisodeConfig(**bad)
