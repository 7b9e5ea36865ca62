"""The MuJoCo scene of one episode, built with `mujoco.MjSpec` from the hand's URDF (no second description).

Contents: the hand from its URDF with the palm link welded to the world (no root joint) at a fixed pose, a
position actuator, damping and armature on every actuated joint, touch sites and sensors on the fingertips,
3-axis force sensors on the child links of the F/T joints, joint position/velocity sensors; the tool as a free
body (collision: its convex parts; visual: its coloured meshes, colours randomised per episode); randomised
lights; a wrist-mounted RGB-D camera (a child of the palm link) looking at the grasp side; optional occluders.

Palm axes are found from the kinematics, for any hand (docs/simulation.md): the finger axis is the mean
direction of the extended fingers (tips at the lower limits clipped to 0, the most deviant finger left out),
the grasp centre is the mean fingertip position at the pre-grasp configuration, the grasp normal is the grasp
centre's direction orthogonal to the finger axis (without the left-out finger), and the lateral axis completes
a right-handed frame (finger x normal).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from kinefuse.errors import InputError
from kinefuse.geometry import R_CV_FROM_MJCAM, K_from_fovy, fovy_from_fy
from kinefuse.geometry.rot3 import matrix_to_quat_wxyz, rotvec_to_matrix, unit
from kinefuse.sim import constants as C
from kinefuse.sim.occluders import (
    Occluder,
    WindowOccluder,
    add_occluders,
    add_window_occluder,
    describe,
    sample_occluders,
    sample_window_occluder,
)

PALM_POS_WORLD_M = (0.0, 0.0, 0.5)  # (m) palm link origin in the world
PREGRASP_FRACTION = 0.5  # pre-grasp: non-first joints at lower + this * range (first joints at mid-range)
OPEN_FRACTION = 0.15  # start: fingers this far into their range (open, clear of the tool)
GRASP_CLEARANCE_M = 0.006  # (m) gap between the main fingertips (pre-grasp) and the tool at the start
TOOL_TILT_STD_DEG = 8.0  # (deg) random tilt of the tool's axis away from the lateral axis at the start
FLOOR_DEPTH_RANGE_M = (0.3, 0.8)  # (m) floor this far below the palm origin, per episode
SYMMETRIC_COS = 0.95  # all extended fingers within ~18 deg of their mean direction: a symmetric hand
# camera direction = normalize(grasp normal + u * finger axis + jitter), u uniform in this range per episode:
# larger u looks from the fingertip side, where the fingers hide more of the tool
CAMERA_UP_TILT_RANGE = (0.3, 1.2)


def _unit(v: np.ndarray) -> np.ndarray:
    return unit(v, "scene: degenerate hand geometry (zero-length axis)")


@dataclass
class PalmAxes:
    """Palm-frame unit axes and points of a hand (metres).

    finger: along the extended fingers; normal: toward the grasp side; lateral: finger x normal;
    grasp_centre_m: mean fingertip centre of the main fingers at the pre-grasp configuration;
    main_fingers: (F,) bool, the fingers kept for the axes (all but the most deviant one: the thumb);
    q_pregrasp, q_open: (J,) rad; q_start: (J,) rad, main fingers at pre-grasp, the others open;
    main_tips_m: (M, 3) main fingertip centres at pre-grasp; main_pads: (M, 3) unit directions in which those
    tips move when the fingers flex further (the pad side).
    """

    finger: np.ndarray
    normal: np.ndarray
    lateral: np.ndarray
    grasp_centre_m: np.ndarray
    q_pregrasp: np.ndarray
    q_open: np.ndarray
    main_fingers: np.ndarray
    q_start: np.ndarray
    main_tips_m: np.ndarray
    main_pads: np.ndarray

    @property
    def R_palm_grasp(self) -> np.ndarray:
        """3x3 columns (normal, lateral, finger) in the palm frame."""
        return np.stack([self.normal, self.lateral, self.finger], axis=1)


def palm_axes(hand) -> PalmAxes:
    """Palm axes and grasp centre of `hand` (a HandSpec) from its forward kinematics."""
    first = hand.joint_index_in_finger == 0
    span = hand.upper - hand.lower
    q_pre = hand.lower + PREGRASP_FRACTION * span
    q_pre[first] = hand.q_mid[first]
    q_open = hand.lower + OPEN_FRACTION * span
    q_open[first] = hand.q_mid[first]
    q_ext = hand.clip(np.zeros(hand.n_joints))
    tips_ext = np.asarray(hand.tip_positions(q_ext))
    fk = hand.fk(q_ext)
    bases = np.stack([np.asarray(fk[f.base_link])[:3, 3] for f in hand.fingers])
    dirs = np.stack([_unit(t - b) for t, b in zip(tips_ext, bases, strict=True)])
    keep = np.ones(len(dirs), bool)
    cos = dirs @ _unit(dirs.mean(axis=0))
    symmetric = bool(cos.min() > SYMMETRIC_COS)
    if (
        len(dirs) >= 3 and not symmetric
    ):  # leave out the most deviant finger (the thumb of an anthropomorphic hand)
        keep[int(np.argmin(cos))] = False
    finger = _unit(dirs[keep].mean(axis=0))
    tips_pre = np.asarray(hand.tip_positions(q_pre))
    g_keep = tips_pre[keep].mean(axis=0)
    if symmetric:  # fingers around an axis, closing toward it: look from the first finger's side
        b0 = bases[0] - np.dot(bases[0], finger) * finger
        normal = _unit(b0 if np.linalg.norm(b0) > 1e-6 else np.cross(finger, [1.0, 0.0, 0.0]))
        keep[:] = False  # no main fingers: all start open and close onto the tool at the grasp centre
    else:
        normal = _unit(g_keep - np.dot(g_keep, finger) * finger)
    lateral = _unit(np.cross(finger, normal))
    q_start = q_pre.copy()
    for i, sl in enumerate(hand.finger_slices()):
        if not keep[i]:
            q_start[sl] = q_open[sl]
    # pad directions: where the main fingertips move when their non-first joints flex further
    q_more = q_pre + 0.02 * span * (~first)
    pad = np.asarray(hand.tip_positions(q_more)) - tips_pre
    pads = np.stack([_unit(v) for v in pad[keep]]) if keep.any() else np.zeros((0, 3))
    return PalmAxes(finger, normal, lateral, g_keep, q_pre, q_open, keep, q_start, tips_pre[keep], pads)


@dataclass
class Scene:
    """A compiled episode scene and the ids the simulator reads and writes (all looked up by name).

    Attributes:
        model: compiled MjModel.
        hand: HandSpec; tool: Tool.
        axes: palm axes (palm frame).
        T_world_palm: 4x4 palm link pose, m.
        T_world_tool0: 4x4 initial tool pose (the guide's start), m.
        K: 3x3 intrinsics of the rendered image, px.
        width, height: rendered image size, px.
        occluders: the occluders in the scene.
        randomisation: JSON-able record of the per-episode draws (camera, lights, colours, physics).
        joint_qpos, joint_dof: (J,) qpos / dof addresses of the hand joints (HandSpec order).
        actuator_ids: (J,) actuator ids.
        tool_body, tool_qpos, tool_dof: tool body id and free-joint addresses.
        tool_collision_geoms, tool_visual_geoms, hand_geoms: geom id arrays.
        tip_geoms: per finger, the collision geom ids of its tip link.
        tip_bodies: (F,) tip link body ids.
        window_occluder: the moving occluder of occluders="windows" (None otherwise); window_mocap: its mocap
            index (-1 without); cam_pos_world_m: (3,) the camera's position in the world (fixed), m.
    """

    model: mujoco.MjModel
    hand: object
    tool: object
    axes: PalmAxes
    T_world_palm: np.ndarray
    T_world_tool0: np.ndarray
    K: np.ndarray
    width: int
    height: int
    occluders: list[Occluder]
    randomisation: dict
    joint_qpos: np.ndarray = field(default=None)
    joint_dof: np.ndarray = field(default=None)
    actuator_ids: np.ndarray = field(default=None)
    tool_body: int = -1
    tool_qpos: int = -1
    tool_dof: int = -1
    tool_collision_geoms: np.ndarray = field(default=None)
    tool_visual_geoms: np.ndarray = field(default=None)
    hand_geoms: np.ndarray = field(default=None)
    tip_geoms: tuple = ()
    tip_bodies: np.ndarray = field(default=None)
    window_occluder: WindowOccluder | None = None
    window_mocap: int = -1
    cam_pos_world_m: np.ndarray = field(default=None)


def _hand_spec(hand) -> mujoco.MjSpec:
    """MjSpec of the hand's URDF, keeping visual geoms and fixed-joint links (tip links carry the touch
    sites); meshes resolved and converted, links above the palm left out (`kinefuse.hand.mujoco_urdf`)."""
    from kinefuse.hand.mujoco_urdf import mujoco_urdf_text

    text = mujoco_urdf_text(hand)
    try:
        return mujoco.MjSpec.from_string(text)
    except Exception as exc:  # mujoco raises ValueError with the parser message
        raise InputError(
            f"{hand.urdf_path}: MuJoCo cannot load the URDF ({' '.join(str(exc).split())})"
        ) from None


def build_scene(
    hand,
    tool,
    rng: np.random.Generator,
    *,
    occluders: str,
    width: int,
    height: int,
    timestep_s: float,
    window_rng: np.random.Generator | None = None,
    frames: int = 0,
    fps: float = C.CAMERA_FPS_DEFAULT,
) -> Scene:
    """Build and compile the episode scene.

    The pieces are added in a fixed order, which is also the order of the draws from `rng`: options, the
    hand (fixed palm, links, drives, sensors), the tool, the lights, the floor, the wrist camera, the
    occluders. The moving occluder of "windows" draws from `window_rng` only, so the rest of a "windows"
    scene is the clean ("none") scene of the same seed.

    Args:
        hand: HandSpec (its URDF is loaded into the MjSpec).
        tool: kinefuse.objects Tool.
        rng: numpy Generator for the per-episode randomisation (same state -> same scene).
        occluders: "none", "physical" (static primitives) or "windows" (no static primitive: the moving
            occluder of the hidden windows, `kinefuse.sim.occluders.sample_window_occluder`).
        width, height: rendered image size, px (K follows: fy = 615 px * height / 480).
        timestep_s: physics step, s.
        window_rng, frames, fps: "windows" only: the moving occluder's generator, the episode's length and
            camera rate (its schedule).

    Returns:
        the Scene.
    """
    axes = palm_axes(hand)
    spec = _hand_spec(hand)
    spec.modelname = f"kinefuse_{hand.name}_{tool.name}"
    _set_options(spec, width, height, timestep_s)

    palm, T_world_palm = _fix_palm(spec, hand, axes)
    _set_hand_links(spec, palm)
    _add_joint_drives(spec, hand)
    _add_touch_sensors(spec, hand)
    _add_ft_sensors(spec, hand)

    T_palm_tool0, pose_draws = _initial_tool_pose(hand, tool, axes, rng)
    T_world_tool0 = T_world_palm @ T_palm_tool0
    look_draws = _add_tool(spec, tool, T_world_tool0, rng)
    light_draws = _add_lights(spec, rng)
    floor_draws = _add_floor(spec, rng)
    tool_centre = T_palm_tool0[:3, 3]
    K, cam_pos, camera_draws = _add_camera(spec, palm, axes, tool_centre, width, height, rng)

    occ: list[Occluder] = []
    window: WindowOccluder | None = None
    cam_world = T_world_palm[:3, :3] @ cam_pos + T_world_palm[:3, 3]
    if occluders == "physical":
        occ = sample_occluders(rng, cam_world, T_world_tool0[:3, 3])
        add_occluders(spec, occ)
    elif occluders not in ("none", "windows"):
        raise InputError(f"occluders: must be 'none', 'physical' or 'windows', got {occluders!r}")
    if occluders == "windows":
        if window_rng is None:
            raise InputError("occluders 'windows': build_scene needs window_rng, frames and fps")
        verts = np.asarray(tool.mesh.vertices, dtype=np.float64)
        window = sample_window_occluder(
            window_rng,
            cam_world,
            T_world_tool0[:3, 3],
            float(np.ptp(verts[:, 2])),
            float(np.max(np.linalg.norm(verts[:, :2], axis=1))),
            int(frames),
            float(fps),
            K,
            width,
            height,
            T_world_tool0[:3, 2],
        )
        add_window_occluder(spec, window)

    try:
        model = spec.compile()
    except Exception as exc:
        raise InputError(f"scene: MuJoCo cannot compile the scene ({' '.join(str(exc).split())})") from None

    randomisation = {
        **camera_draws,
        **pose_draws,
        **look_draws,
        **light_draws,
        **floor_draws,
        "occluders": describe(occ) + ([window.to_dict()] if window is not None else []),
    }
    scene = Scene(
        model, hand, tool, axes, T_world_palm, T_world_tool0, K, int(width), int(height), occ, randomisation
    )
    scene.window_occluder = window
    scene.cam_pos_world_m = cam_world
    _resolve_ids(scene)
    if window is not None:
        from kinefuse.sim.occluders import WINDOW_OCCLUDER

        scene.window_mocap = int(model.body_mocapid[model.body(WINDOW_OCCLUDER).id])
    return scene


def _set_options(spec: mujoco.MjSpec, width: int, height: int, timestep_s: float) -> None:
    """Physics options (step, gravity, elliptic cones, implicit integrator) and the offscreen renderer's."""
    spec.option.timestep = float(timestep_s)
    spec.option.gravity = list(C.GRAVITY_M_S2)
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = C.IMPRATIO
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0
    spec.visual.global_.offwidth = max(int(width), 640)
    spec.visual.global_.offheight = max(int(height), 480)
    spec.stat.extent = 1.0  # so that map.znear / zfar are in metres
    spec.stat.center = list(PALM_POS_WORLD_M)
    spec.visual.map.znear = C.CAMERA_ZNEAR_M
    spec.visual.map.zfar = C.CAMERA_ZFAR_M


def _fix_palm(spec: mujoco.MjSpec, hand, axes: PalmAxes) -> tuple[mujoco.MjsBody, np.ndarray]:
    """Place the palm link (the URDF root, welded to the world) palm up; returns it and T_world_palm.

    Palm up: grasp normal -> world +z, lateral -> world +x, finger axis -> world +y.
    """
    palm = spec.body(hand.palm_link)
    if palm is None or palm.parent.name != "world":
        raise InputError(f"{hand.urdf_path}: palm link {hand.palm_link!r} is not the URDF root")
    R_world_gaxes = np.stack([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], axis=1)
    R_world_palm = R_world_gaxes @ axes.R_palm_grasp.T
    palm.pos = list(PALM_POS_WORLD_M)
    palm.quat = matrix_to_quat_wxyz(R_world_palm).tolist()
    T_world_palm = np.eye(4)
    T_world_palm[:3, :3] = R_world_palm
    T_world_palm[:3, 3] = PALM_POS_WORLD_M
    return palm, T_world_palm


def _set_hand_links(spec: mujoco.MjSpec, palm: mujoco.MjsBody) -> None:
    """Hand links gravity compensated (as a real hand's joint controller does), palm-child contacts excluded,
    the hand's contact parameters; without visual geoms in the URDF the collision geoms are drawn."""
    for b in spec.bodies:
        if b.name not in ("world", palm.name):
            b.gravcomp = 1.0
    for child in palm.bodies:  # the palm is welded to the world, so MuJoCo's parent filter does not apply
        spec.add_exclude(bodyname1=palm.name, bodyname2=child.name)
    has_visual = any(g.group == C.GROUP_HAND_VISUAL for g in spec.geoms)
    for g in spec.geoms:
        if g.contype or g.conaffinity:
            g.solref = list(C.CONTACT_SOLREF)
            g.solimp = list(C.CONTACT_SOLIMP)
            g.friction = list(C.HAND_FRICTION)
            g.condim = C.TOOL_CONDIM
            if not has_visual:
                g.group = C.GROUP_HAND_VISUAL


def _add_joint_drives(spec: mujoco.MjSpec, hand) -> None:
    """Per hand joint: damping and armature, a position actuator within the joint limits, and the joint
    position and velocity sensors."""
    for k, name in enumerate(hand.joint_names):
        j = spec.joint(name)
        if j is None:
            raise InputError(f"{hand.urdf_path}: MuJoCo model lacks joint {name!r}")
        j.damping = [C.JOINT_DAMPING_NM_S_RAD, 0.0, 0.0]  # (linear, polynomial terms)
        j.armature = C.JOINT_ARMATURE_KG_M2
        act = spec.add_actuator(name=C.actuator(name), target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=C.ACTUATOR_KP_NM_RAD, kv=C.ACTUATOR_KV_NM_S_RAD)
        act.ctrlrange = [float(hand.lower[k]), float(hand.upper[k])]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-C.ACTUATOR_FORCE_LIMIT_NM, C.ACTUATOR_FORCE_LIMIT_NM]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        spec.add_sensor(
            name=C.joint_pos_sensor(name),
            type=mujoco.mjtSensor.mjSENS_JOINTPOS,
            objtype=mujoco.mjtObj.mjOBJ_JOINT,
            objname=name,
        )
        spec.add_sensor(
            name=C.joint_vel_sensor(name),
            type=mujoco.mjtSensor.mjSENS_JOINTVEL,
            objtype=mujoco.mjtObj.mjOBJ_JOINT,
            objname=name,
        )


def _add_touch_sensors(spec: mujoco.MjSpec, hand) -> None:
    """A touch sensor on a site around the tip of each finger with contact sensing."""
    for f in hand.fingers:
        if not f.contact:
            continue
        tip = spec.body(f.tip_link)
        tip.add_site(
            name=C.touch_site(f.name),
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[f.tip_radius + C.TOUCH_SITE_MARGIN_M, 0, 0],
            pos=list(f.tip_centre_m),
            group=5,
        )
        spec.add_sensor(
            name=C.touch_sensor(f.name),
            type=mujoco.mjtSensor.mjSENS_TOUCH,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=C.touch_site(f.name),
        )


def _add_ft_sensors(spec: mujoco.MjSpec, hand) -> None:
    """A force sensor on the child link of each joint with F/T (hand.ft_mask)."""
    for name, ft in zip(hand.joint_names, hand.ft_mask, strict=True):
        if not ft:
            continue
        child = spec.joint(name).parent
        child.add_site(name=C.ft_site(name), group=5)
        spec.add_sensor(
            name=C.ft_sensor(name),
            type=mujoco.mjtSensor.mjSENS_FORCE,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=C.ft_site(name),
        )


def _initial_tool_pose(hand, tool, axes: PalmAxes, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """The tool's start pose in the palm frame, T_palm_tool0, and its draws (roll about the tool axis, tilt).

    The tool lies along the lateral axis, rolled and tilted at random, in front of the main fingertip pads and
    clear of them by GRASP_CLEARANCE_M, so that they close onto it from outside.
    """
    roll = rng.uniform(0.0, 2.0 * np.pi)
    tilt_axis = _unit(np.cross(axes.lateral, rng.normal(size=3)))
    tilt = np.radians(TOOL_TILT_STD_DEG) * rng.standard_normal()
    R_palm_tool = np.stack([axes.normal, np.cross(axes.lateral, axes.normal), axes.lateral], axis=1)
    R_palm_tool = rotvec_to_matrix(tilt_axis * tilt) @ R_palm_tool @ rotvec_to_matrix([0.0, 0.0, roll])
    T_palm_tool0 = np.eye(4)
    T_palm_tool0[:3, :3] = R_palm_tool
    tool_radius = float(np.max(np.linalg.norm(np.asarray(tool.mesh.vertices)[:, :2], axis=1)))
    tip_radius = max(f.tip_radius for f in hand.fingers)
    reach = tip_radius + tool_radius + GRASP_CLEARANCE_M
    if axes.main_fingers.any():
        tool_centre = (axes.main_tips_m + reach * axes.main_pads).mean(axis=0)
    else:  # symmetric hand: at the mean pre-grasp fingertip position, fingers start open
        tool_centre = axes.grasp_centre_m
    T_palm_tool0[:3, 3] = tool_centre
    return T_palm_tool0, {"tool_roll_rad": float(roll), "tool_tilt_rad": float(tilt)}


def _add_tool(spec: mujoco.MjSpec, tool, T_world_tool0: np.ndarray, rng: np.random.Generator) -> dict:
    """The tool as a free body at T_world_tool0: convex collision parts and coloured visual meshes, with a
    random share of its weight compensated and a random tint and gloss. Returns the draws."""
    from kinefuse.objects import add_to_spec

    body = spec.worldbody.add_body(
        name=C.TOOL_BODY,
        pos=T_world_tool0[:3, 3].tolist(),
        quat=matrix_to_quat_wxyz(T_world_tool0[:3, :3]).tolist(),
    )
    free = body.add_freejoint(name=C.TOOL_JOINT)
    free.armature = C.TOOL_ARMATURE
    geoms = add_to_spec(spec, body, tool, prefix="tool_", density=C.TOOL_DENSITY_KG_M3)
    gravcomp = float(rng.uniform(*C.TOOL_GRAVCOMP_RANGE))
    body.gravcomp = gravcomp
    colour_mix = float(rng.uniform(0.0, 0.6))
    colour_target = rng.uniform(0.05, 0.95, size=3)
    specular = float(rng.uniform(0.1, 0.7))
    shininess = float(rng.uniform(0.1, 0.8))
    n_col = 0
    for g in geoms:
        if g.contype or g.conaffinity:
            g.group = C.GROUP_TOOL_COLLISION
            g.name = C.tool_collision_geom(n_col)
            n_col += 1
            g.condim = C.TOOL_CONDIM
            g.friction = list(C.TOOL_FRICTION)
            g.solref = list(C.CONTACT_SOLREF)
            g.solimp = list(C.CONTACT_SOLIMP)
        else:
            g.group = C.GROUP_TOOL_VISUAL
            rgba = np.asarray(g.rgba, dtype=np.float64)
            rgba[:3] = (1.0 - colour_mix) * rgba[:3] + colour_mix * colour_target
            if g.material:  # a textured mesh's own material (objects.mjspec): the same draws on it
                mat = spec.material(g.material)
                mat.rgba, mat.specular, mat.shininess = rgba.tolist(), specular, shininess
                continue
            mat = spec.add_material(
                name=f"{C.TOOL_MATERIAL}_{g.name}", rgba=rgba.tolist(), specular=specular, shininess=shininess
            )
            g.material = mat.name
    return {
        "tool_gravcomp": gravcomp,
        "tool_colour_mix": colour_mix,
        "tool_colour_target_rgb": colour_target.tolist(),
        "tool_specular": specular,
        "tool_shininess": shininess,
    }


def _add_lights(spec: mujoco.MjSpec, rng: np.random.Generator) -> dict:
    """A random headlight and 1-2 directional lights from above, slightly tinted. Returns the draws."""
    head_amb = float(rng.uniform(0.05, 0.3))
    head_dif = float(rng.uniform(0.2, 0.6))
    spec.visual.headlight.ambient = [head_amb] * 3
    spec.visual.headlight.diffuse = [head_dif] * 3
    spec.visual.headlight.specular = [0.1] * 3
    lights = []
    for i in range(int(rng.integers(1, 3))):
        d = rng.normal(size=3)
        d[2] = -abs(d[2]) - 0.5  # from above
        d = _unit(d)
        pos = np.asarray(PALM_POS_WORLD_M) - 1.0 * d
        diffuse = float(rng.uniform(0.3, 0.9))
        tint = np.clip(diffuse * (1.0 + rng.normal(0.0, 0.05, size=3)), 0.0, 1.0)
        spec.worldbody.add_light(
            name=f"{C.LIGHT_PREFIX}{i}",
            pos=pos.tolist(),
            dir=d.tolist(),
            diffuse=tint.tolist(),
            specular=[0.2] * 3,
            castshadow=False,
            type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        )
        lights.append({"dir": d.tolist(), "diffuse_rgb": tint.tolist()})
    return {"headlight_ambient": head_amb, "headlight_diffuse": head_dif, "lights": lights}


def _add_floor(spec: mujoco.MjSpec, rng: np.random.Generator) -> dict:
    """The background: a textured floor (checker or gradient) far below the hand, visual only. Returns the
    draws."""
    rgb1 = rng.uniform(0.1, 0.9, size=3)
    rgb2 = np.clip(rgb1 + rng.normal(0.0, 0.25, size=3), 0.0, 1.0)
    floor_builtin = [mujoco.mjtBuiltin.mjBUILTIN_CHECKER, mujoco.mjtBuiltin.mjBUILTIN_GRADIENT][
        int(rng.integers(2))
    ]
    spec.add_texture(
        name=C.FLOOR_TEXTURE,
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=floor_builtin,
        rgb1=rgb1.tolist(),
        rgb2=rgb2.tolist(),
        width=256,
        height=256,
    )
    floor_mat = spec.add_material(name=C.FLOOR_MATERIAL, texrepeat=[8, 8], reflectance=0.0)
    floor_mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = C.FLOOR_TEXTURE
    floor_z = float(PALM_POS_WORLD_M[2] - rng.uniform(*FLOOR_DEPTH_RANGE_M))
    spec.worldbody.add_geom(
        name=C.FLOOR_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[2.0, 2.0, 0.1],
        pos=[0.0, 0.0, floor_z],
        material=C.FLOOR_MATERIAL,
        contype=0,
        conaffinity=0,
        group=C.GROUP_BACKGROUND,
    )
    return {"floor_z_m": floor_z, "floor_rgb": [rgb1.tolist(), rgb2.tolist()]}


def _add_camera(
    spec: mujoco.MjSpec,
    palm: mujoco.MjsBody,
    axes: PalmAxes,
    tool_centre: np.ndarray,
    width: int,
    height: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """The wrist camera, a child of the palm link, looking at the tool with D435i-like colour intrinsics.

    Returns K, the camera position in the palm frame (m) and the draws.
    """
    dist = float(rng.uniform(*C.CAMERA_DISTANCE_RANGE_M))
    jitter_dir = rng.normal(0.0, 0.1, size=3)
    up_tilt = float(rng.uniform(*CAMERA_UP_TILT_RANGE))
    view = _unit(
        axes.normal + up_tilt * axes.finger + jitter_dir - np.dot(jitter_dir, axes.normal) * axes.normal
    )
    cam_pos = tool_centre + dist * view + rng.normal(0.0, C.CAMERA_JITTER_POS_M, size=3)
    fwd = _unit(tool_centre - cam_pos)  # OpenCV +z
    down = _unit(-axes.finger + np.dot(axes.finger, fwd) * fwd)  # OpenCV +y: image down = -finger axis
    right = np.cross(down, fwd)  # OpenCV +x
    R_palm_cv = np.stack([right, down, fwd], axis=1)
    R_palm_cv = rotvec_to_matrix(np.radians(C.CAMERA_JITTER_ROT_DEG) * rng.standard_normal(3)) @ R_palm_cv
    R_palm_mjcam = R_palm_cv @ R_CV_FROM_MJCAM  # R_CV_FROM_MJCAM is its own inverse
    fy = C.FX_PX_AT_480 * height / 480.0
    fovy = float(fovy_from_fy(fy, height))
    palm.add_camera(
        name=C.CAMERA, pos=cam_pos.tolist(), quat=matrix_to_quat_wxyz(R_palm_mjcam).tolist(), fovy=fovy
    )
    K = K_from_fovy(fovy, width, height)
    draws = {
        "camera_distance_m": dist,
        "camera_up_tilt": up_tilt,
        "camera_pos_palm_m": cam_pos.tolist(),
        "fovy_deg": fovy,
    }
    return K, cam_pos, draws


def _resolve_ids(s: Scene) -> None:
    m = s.model
    s.joint_qpos = np.array([m.joint(n).qposadr[0] for n in s.hand.joint_names], dtype=np.int64)
    s.joint_dof = np.array([m.joint(n).dofadr[0] for n in s.hand.joint_names], dtype=np.int64)
    s.actuator_ids = np.array([m.actuator(C.actuator(n)).id for n in s.hand.joint_names], dtype=np.int64)
    s.tool_body = m.body(C.TOOL_BODY).id
    s.tool_qpos = int(m.joint(C.TOOL_JOINT).qposadr[0])
    s.tool_dof = int(m.joint(C.TOOL_JOINT).dofadr[0])
    body_of = m.geom_bodyid
    collide = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
    s.tool_collision_geoms = np.flatnonzero((body_of == s.tool_body) & collide)
    s.tool_visual_geoms = np.flatnonzero((body_of == s.tool_body) & (m.geom_group == C.GROUP_TOOL_VISUAL))
    hand_bodies = {m.body(n).id for n in s.hand.link_names if _has_body(m, n)}
    s.hand_geoms = np.flatnonzero(np.isin(body_of, sorted(hand_bodies)) & collide)
    s.tip_bodies = np.array([m.body(f.tip_link).id for f in s.hand.fingers], dtype=np.int64)
    s.tip_geoms = tuple(np.flatnonzero((body_of == b) & collide) for b in s.tip_bodies)


def _has_body(m: mujoco.MjModel, name: str) -> bool:
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name) >= 0
