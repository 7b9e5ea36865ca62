"""`simulate_episode(config, seed) -> (arrays, attrs)`: one in-hand manipulation episode, episode schema.

Sequence: build the scene (randomised from the seed), put the fingers open, close them on the tool for
SETTLE_TIME_S while the guide holds it (not recorded), then record `frames` camera frames, `substeps` physics
steps apart. Each frame is captured after `mj_forward`, so poses, sensors and images belong to the same state.

Random streams: `np.random.SeedSequence(seed).spawn(5)` -> scene randomisation, motion, depth noise, force
noise, and the moving occluder of occluders="windows" (drawn from only there: the first four are those of
`spawn(4)`, so the other modes draw exactly what they always drew); each stream is drawn in a fixed order, so
the same config and seed give bitwise the same arrays.

Drop: the episode ends early (arrays have T' < frames frames, attrs["dropped"] = 1, attrs["drop_frame"]) when
the tool centre is farther than DROP_DISTANCE_M from its initial position or no hand-tool contact exists for
DROP_NO_CONTACT_FRAMES consecutive frames.
"""

from __future__ import annotations

import hashlib
import time
from functools import cache
from pathlib import Path

import mujoco
import numpy as np

from kinefuse import schema as S
from kinefuse.errors import InputError
from kinefuse.geometry import R_CV_FROM_MJCAM
from kinefuse.sim import constants as C
from kinefuse.sim.config import EpisodeConfig
from kinefuse.sim.depth import apply_depth_model
from kinefuse.sim.haptics import HapticReader, hand_tool_contacts
from kinefuse.sim.motions import make_motion
from kinefuse.sim.render import SceneRenderer
from kinefuse.sim.scene import build_scene


@cache
def _load_hand(urdf: str | None, sensing: str | None = None, palm: str | None = None, package_path=()):
    from kinefuse.hand import load_hand

    if urdf is None and sensing is None and palm is None and not package_path:
        return load_hand()
    return load_hand(urdf, sensing, palm=palm, package_path=list(package_path))


def hand_of(config: EpisodeConfig):
    """The HandSpec an EpisodeConfig simulates (loaded once per process)."""
    return _load_hand(config.hand_urdf, config.hand_sensing, config.hand_palm, tuple(config.package_path))


def tool_of(config: EpisodeConfig):
    """The Tool an EpisodeConfig simulates: a built-in, or its mesh file (loaded once per process)."""
    from kinefuse.objects import resolve_tool

    return resolve_tool(config.tool, config.tool_scale, config.tool_symmetry)


@cache
def _sha256(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _inv(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


_FLIP_T = np.asarray(R_CV_FROM_MJCAM, dtype=np.float64).T


def _T_world_cam(data: mujoco.MjData, cam: int) -> np.ndarray:
    """OpenCV camera pose in the world: kinefuse.geometry.T_world_cam_from_mujoco in numpy (bitwise the same:
    a product with a signed permutation is exact, whatever the summation order), without its per-call tensor
    conversions (~1 ms per frame)."""
    T = np.eye(4)
    T[:3, :3] = data.cam_xmat[cam].reshape(3, 3) @ _FLIP_T
    T[:3, 3] = data.cam_xpos[cam]
    return T


def _body_T(data: mujoco.MjData, body: int) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = data.xmat[body].reshape(3, 3)
    T[:3, 3] = data.xpos[body]
    return T


# image stacks kept for simulate_episode(..., reuse_buffers=True): (T, H, W) -> (rgb, depth, mask)
_IMAGE_BUFFERS: dict[tuple[int, int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _image_stacks(T: int, height: int, width: int, reuse: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """rgb (T,H,W,3) uint8, depth (T,H,W) float32 and mask (T,H,W) uint8 stacks for one episode.

    Fresh ones cost a page fault on every page at first write (2.4 MB per 640x480 frame, several ms per frame
    in a VM); with `reuse` the stacks of the previous call of the same size are handed out again (each
    recorded frame is overwritten whole, the rest is cut off, so the content does not depend on it).
    """
    if not reuse:
        return (
            np.zeros((T, height, width, 3), np.uint8),
            np.zeros((T, height, width), np.float32),
            np.zeros((T, height, width), np.uint8),
        )
    key = (T, height, width)
    if key not in _IMAGE_BUFFERS:
        _IMAGE_BUFFERS.clear()  # one size at a time
        _IMAGE_BUFFERS[key] = _image_stacks(T, height, width, False)
    return _IMAGE_BUFFERS[key]


def simulate_episode(
    config: EpisodeConfig, seed: int, *, reuse_buffers: bool = False
) -> tuple[dict[str, np.ndarray], dict]:
    """Simulate one episode.

    Args:
        config: the EpisodeConfig.
        seed: int >= 0; same config + seed -> bitwise identical arrays.
        reuse_buffers: write the rgb, depth and mask stacks into those of the previous call with
            reuse_buffers=True (same size), which that call's arrays then no longer own: for a caller that is
            done with each episode before it simulates the next (the generate worker: write, then forget).

    Returns:
        arrays: rgb (T,H,W,3) uint8; depth (T,H,W) float32 m (0 = invalid); mask (T,H,W) uint8;
            visible_fraction (T,) float32; T_cam_obj (T,4,4) float64 (OpenCV camera); joint_pos (T,J) float64
            rad; joint_vel (T,J) float64 rad/s; contact (T,J) uint8; force (T,J,3) float64 N (child-link
            frame, noisy); ft_available (T,J) uint8; timestamps (T,) float64 s; penetration_m (T,) float32
            (deepest hand-tool penetration since the previous frame, m); K (3,3) float64; T_cam_palm (4,4)
            float64. T = config.frames unless the tool was dropped (docs/simulation.md, "Drop"; a motion with
            an `on_frame` method adds its own rule, e.g. "held": no fingertip on the tool for 15 frames).
        attrs: hand_name, hand_urdf_sha256, object_name, occluders (list of dicts), seed, fps, dropped (0/1),
            drop_frame (-1 if none), frames, max_penetration_m, contact_share, tip_contact_share,
            finger_contact_share (the grasp check, `grasp_summary`), ft_noise_std_N, contact_threshold_N,
            timestep_s, substeps, motion (dict), randomisation (dict), sim_seconds.
    """
    if not isinstance(config, EpisodeConfig):
        raise InputError(f"config: expected an EpisodeConfig, got {type(config).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InputError(f"seed: must be an int >= 0, got {seed!r}")
    t_start = time.perf_counter()
    rng_scene, rng_motion, rng_depth, rng_force, rng_window = (
        np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(5)
    )

    hand = hand_of(config)
    tool = tool_of(config)
    scene, m, d = _start_scene(config, hand, tool, rng_scene, rng_window)
    T = config.frames
    motion = make_motion(config.motion, scene, T / config.fps)
    motion.reset(rng_motion)
    reader = HapticReader(m, hand)
    ft_sigma = float(rng_force.uniform(*C.FT_NOISE_STD_RANGE_N))
    _settle(m, d, motion, config.timestep_s)

    width, height = config.image_size
    out = _episode_arrays(T, hand.n_joints, height, width, config.fps, reuse_buffers)
    T_cam_palm, dropped, drop_frame, n_frames, touching = _record_frames(
        config, scene, m, d, motion, reader, out, rng_depth, rng_force, ft_sigma
    )
    out = _finished_arrays(out, n_frames, seed, scene, T_cam_palm)

    attrs = {
        S.ATTR_HAND_NAME: hand.name,
        S.ATTR_HAND_URDF_SHA256: _sha256(str(hand.urdf_path)),
        S.ATTR_OBJECT_NAME: tool.name,
        S.ATTR_OCCLUDERS: scene.randomisation["occluders"],
        S.ATTR_SEED: int(seed),
        S.ATTR_FPS: float(config.fps),
        S.ATTR_DROPPED: int(dropped),
        "drop_frame": int(drop_frame),
        "frames": int(n_frames),
        "max_penetration_m": float(out[S.PENETRATION_M].max()),
        **grasp_summary(touching[:n_frames], out[S.CONTACT], hand),
        "ft_noise_std_N": ft_sigma,
        "contact_threshold_N": C.CONTACT_THRESHOLD_N,
        "timestep_s": config.timestep_s,
        "substeps": config.substeps,
        "motion": motion.describe(),
        "randomisation": scene.randomisation,
        "sim_seconds": time.perf_counter() - t_start,
    }
    return out, attrs


def _start_scene(config: EpisodeConfig, hand, tool, rng_scene, rng_window):
    """The episode's scene (randomised from `rng_scene`; the moving occluder's from `rng_window`), its MjData
    with the fingers open, forwarded. Returns (scene, model, data)."""
    width, height = config.image_size
    scene = build_scene(
        hand,
        tool,
        rng_scene,
        occluders=config.occluders,
        width=width,
        height=height,
        timestep_s=config.timestep_s,
        window_rng=rng_window if config.occluders == "windows" else None,
        frames=config.frames,
        fps=config.fps,
    )
    m = scene.model
    d = mujoco.MjData(m)
    d.qpos[scene.joint_qpos] = scene.axes.q_start
    d.ctrl[scene.actuator_ids] = scene.axes.q_start
    mujoco.mj_forward(m, d)
    return scene, m, d


def _settle(m: mujoco.MjModel, d: mujoco.MjData, motion, dt: float) -> None:
    """Close the fingers on the tool before the first frame (not recorded): SETTLE_TIME_S, or the motion's
    own `settle_s`, of physics steps at negative motion times."""
    n_settle = int(round(getattr(motion, "settle_s", C.SETTLE_TIME_S) / dt))  # a motion may set its own
    for i in range(n_settle):
        motion.step(m, d, (i - n_settle) * dt)
        mujoco.mj_step(m, d)


def _episode_arrays(
    T: int, J: int, height: int, width: int, fps: float, reuse: bool
) -> dict[str, np.ndarray]:
    """The episode's arrays for T frames of J joints, zeroed (the image stacks: `_image_stacks`), timestamps
    filled in."""
    rgb_stack, depth_stack, mask_stack = _image_stacks(T, height, width, reuse)
    return {
        S.RGB: rgb_stack,
        S.DEPTH: depth_stack,
        S.MASK: mask_stack,
        S.VISIBLE_FRACTION: np.zeros(T, np.float32),
        S.T_CAM_OBJ: np.zeros((T, 4, 4)),
        S.JOINT_POS: np.zeros((T, J)),
        S.JOINT_VEL: np.zeros((T, J)),
        S.CONTACT: np.zeros((T, J), np.uint8),
        S.FORCE: np.zeros((T, J, 3)),
        S.FT_AVAILABLE: np.zeros((T, J), np.uint8),
        S.TIMESTAMPS: np.arange(T, dtype=np.float64) / float(fps),
        S.PENETRATION_M: np.zeros(T, np.float32),
    }


def _record_frames(
    config: EpisodeConfig,
    scene,
    m: mujoco.MjModel,
    d: mujoco.MjData,
    motion,
    reader: HapticReader,
    out: dict[str, np.ndarray],
    rng_depth: np.random.Generator,
    rng_force: np.random.Generator,
    ft_sigma: float,
) -> tuple[np.ndarray | None, int, int, int, np.ndarray]:
    """Step, render and read the hand for each frame into `out` until the episode ends or drops the tool.

    Returns T_cam_palm (4,4), dropped (0/1), drop_frame (-1 if none), the frames recorded and the (T,) bool
    frames with any hand-tool contact (the grasp check).
    """
    T = config.frames
    dt = config.timestep_s
    hand_mask = np.zeros(m.ngeom, bool)
    hand_mask[scene.hand_geoms] = True
    tool_mask = np.zeros(m.ngeom, bool)
    tool_mask[scene.tool_collision_geoms] = True
    cam_id = m.camera(C.CAMERA).id
    on_frame = getattr(motion, "on_frame", None)  # a motion's own drop rule, called after every frame
    T_cam_palm = None
    dropped, drop_frame, no_contact = 0, -1, 0
    touching = np.zeros(T, bool)  # the grasp check: frames with any hand-tool contact
    n_frames = T
    window = scene.window_occluder
    width, height = config.image_size
    with SceneRenderer(m, width, height, scene.tool_visual_geoms) as renderer:
        for k in range(T):
            pen = 0.0
            if k > 0:
                for s in range(config.substeps):
                    motion.step(m, d, ((k - 1) * config.substeps + s) * dt)
                    mujoco.mj_step(m, d)
                    pen = max(pen, hand_tool_contacts(d, hand_mask, tool_mask)[0])
            if window is not None:  # the moving occluder (visual only) on this frame's camera -> tool ray
                _place_window(scene, d, k)
            mujoco.mj_forward(m, d)
            pen_now, n_contacts = hand_tool_contacts(d, hand_mask, tool_mask)
            out[S.PENETRATION_M][k] = max(pen, pen_now)

            T_cam_world = _inv(_T_world_cam(d, cam_id))
            if T_cam_palm is None:
                T_cam_palm = T_cam_world @ scene.T_world_palm
            out[S.T_CAM_OBJ][k] = T_cam_world @ _body_T(d, scene.tool_body)

            frame = renderer.render(d, rgb_out=out[S.RGB][k], mask_out=out[S.MASK][k])
            out[S.VISIBLE_FRACTION][k] = frame.visible_fraction
            out[S.DEPTH][k] = (
                apply_depth_model(frame.depth_m, scene.K, rng_depth) if config.depth_noise else frame.depth_m
            )
            _read_haptics(out, k, reader.read(d), rng_force, ft_sigma)

            touching[k] = n_contacts > 0
            no_contact = no_contact + 1 if n_contacts == 0 else 0
            far = float(np.linalg.norm(d.xpos[scene.tool_body] - scene.T_world_tool0[:3, 3]))
            motion_drop = bool(on_frame(m, d, k)) if on_frame is not None else False
            if far > C.DROP_DISTANCE_M or no_contact >= C.DROP_NO_CONTACT_FRAMES or motion_drop:
                dropped, drop_frame, n_frames = 1, k, k + 1
                break
    return T_cam_palm, dropped, drop_frame, n_frames, touching


def _read_haptics(
    out: dict[str, np.ndarray], k: int, h, rng_force: np.random.Generator, ft_sigma: float
) -> None:
    """Frame k's joint states, contacts and noisy forces (where a sensor reads them) from the reading `h`."""
    out[S.JOINT_POS][k] = h.joint_pos
    out[S.JOINT_VEL][k] = h.joint_vel
    out[S.CONTACT][k] = h.contact
    noise = rng_force.normal(0.0, ft_sigma, size=out[S.FORCE].shape[1:])  # (J, 3)
    out[S.FORCE][k] = np.where(h.ft_available[:, None] > 0, h.force_N + noise, 0.0)
    out[S.FT_AVAILABLE][k] = h.ft_available


def _finished_arrays(
    out: dict[str, np.ndarray], n_frames: int, seed: int, scene, T_cam_palm: np.ndarray | None
) -> dict[str, np.ndarray]:
    """The recorded frames of `out` (cut to n_frames after a drop), checked finite, plus K and T_cam_palm."""
    if n_frames < len(out[S.TIMESTAMPS]):
        out = {key: v[:n_frames] for key, v in out.items()}
    for key in (S.T_CAM_OBJ, S.JOINT_POS, S.JOINT_VEL, S.FORCE):
        if not np.all(np.isfinite(out[key])):
            raise RuntimeError(f"simulate_episode: non-finite {key} (seed {seed}); the simulation diverged")
    out[S.K] = np.asarray(scene.K, dtype=np.float64)
    out[S.T_CAM_PALM] = T_cam_palm
    return out


def _place_window(scene, d: mujoco.MjData, k: int) -> None:
    """Set the moving occluder's mocap pose for frame k from the tool's current pose (its free joint's qpos:
    the state after the last physics step)."""
    q = d.qpos[scene.tool_qpos : scene.tool_qpos + 7]
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q[3:7])
    pos, quat = scene.window_occluder.pose(k, scene.cam_pos_world_m, q[:3], R.reshape(3, 3)[:, 2])
    d.mocap_pos[scene.window_mocap] = pos
    d.mocap_quat[scene.window_mocap] = quat


def grasp_summary(touching: np.ndarray, contact: np.ndarray, hand) -> dict:
    """The grasp check of an episode: how much of it the hand held the tool.

    Args:
        touching: (T,) bool, frames with any hand-tool contact.
        contact: (T, J) uint8 fingertip contact sensors (joint-indexed, `hand.contact_mask`).
        hand: the HandSpec.

    Returns:
        contact_share: share of frames with hand-tool contact; tip_contact_share: share of frames with at
        least one fingertip contact sensor on; finger_contact_share: {finger: share of frames its tip sensor
        is on} for the fingers with a contact sensor.
    """
    n = max(1, len(touching))
    tips = np.asarray(contact, dtype=bool)[:, np.asarray(hand.contact_mask, dtype=bool)]
    per_finger = {
        f.name: round(float(contact[:, hand.joint_names.index(f.joints[-1])].sum()) / n, 6)
        for f in hand.fingers
        if f.contact
    }
    return {
        "contact_share": round(float(np.count_nonzero(touching)) / n, 6),
        "tip_contact_share": round(float(np.count_nonzero(tips.any(axis=1))) / n, 6) if tips.size else 0.0,
        "finger_contact_share": per_finger,
    }


def bench_simulate(
    frames: int = 150,
    episodes: int = 2,
    occluders: str = "physical",
    width: int = 640,
    height: int = 480,
    seed: int = 0,
) -> dict:
    """Frames/s of `simulate_episode` (physics + RGB-D render + depth model + haptics) in this process.

    Args:
        frames: frames per episode. episodes: episodes timed (after one untimed 2-frame warm-up).
        occluders: "none", "physical" or "windows". width, height: image size, px. seed: first episode
            seed.

    Returns:
        dict: frames_per_s (wall clock), s_per_frame, frames_per_cpu_s (this process's CPU time, all threads:
        less sensitive to other load on the machine), load_average_1min, frames, episodes, image, occluders,
        mujoco_gl, max_penetration_mm.
    """
    import os

    simulate_episode(EpisodeConfig(frames=2, width=width, height=height, occluders=occluders), seed)
    n, pen, t0, c0 = 0, 0.0, time.perf_counter(), time.process_time()
    for i in range(episodes):
        arrays, attrs = simulate_episode(
            EpisodeConfig(frames=frames, width=width, height=height, occluders=occluders), seed + i
        )
        n += len(arrays["timestamps"])
        pen = max(pen, attrs["max_penetration_m"])
    dt = time.perf_counter() - t0
    cpu = time.process_time() - c0
    return {
        "frames_per_s": n / dt,
        "s_per_frame": dt / n,
        "frames_per_cpu_s": n / cpu,
        "load_average_1min": os.getloadavg()[0],
        "frames": n,
        "episodes": episodes,
        "image": f"{width}x{height}",
        "occluders": occluders,
        "mujoco_gl": os.environ.get("MUJOCO_GL", ""),
        "max_penetration_mm": 1000.0 * pen,
    }
