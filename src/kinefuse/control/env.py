"""`kinefuse/ToolTipReorient-v0`: reorient a grasped tool so that its tip and axis meet a target (paper IV-C).

The scene is the data scene (`kinefuse.sim.scene.build_scene`: our hand, palm welded, wrist RGB-D camera, the
tool as a free body, 60-100 % of its weight carried by body gravity compensation), without occluders.

Episode (docs/manipulation.md):
- reset: a new scene from the episode seed; the guide of the data simulator closes the fingers on the tool
  (SETTLE_TIME_S), then the grasp model below takes over and the hand holds still for RELEASE_S. If the tool
  is lost in that time, the next draw of the seed's generator is tried.
- grasp model: a fingertip grasp that PPO could exploit in an hour of CPU needs contact mechanics our rigid
  MuJoCo fingertips do not give (released, the pencil slides out or drops into the palm within ~1 s, and a
  finger motion barely moves it there). The environment therefore keeps the data simulator's compliant guide,
  now driven by the fingers: the tool is pulled toward the pose that moves with the fingertips (the rigid
  best fit, Kabsch, of the current fingertip centres to where they were in the tool frame when the grasp was
  taken), with the guide's clipped wrench (2 N, 0.15 N m), so contacts, joint torques and F/T still come from
  the physics. The grasp holds while at least GRASP_MIN_FINGERS fingertips are within GRASP_REACH_M of the
  tool's surface; otherwise the guide lets go and the tool falls. When the fingertips move apart
  from the grasp (fit residual above SLIP_M) the grasp slips: it is re-taken where the tool is.
- target: a tool pose that is reachable by construction, drawn by kinematics (no simulated probe): a random
  rigid motion of the tool (a turn of 9-TARGET_MAX_DEG deg about an axis across the tool's, a shift up to
  TARGET_MAX_MOVE_M), kept when it is at least TARGET_MIN_TIP_M or TARGET_MIN_ANGLE_DEG away from the current
  pose, within TARGET_MAX_SHIFT_M of where the tool settled, the fingers can carry the grasped fingertips
  along with it (damped least-squares IK within the joint limits, error <= TARGET_MAX_RESIDUAL_M) and no
  finger link or the palm would cut into the tool there (mj_collision); TARGET_TRIES draws, else back to the
  settled pose. `target_q` keeps the finger posture that reaches it; `info["target_fallbacks"]` counts the
  draws that found nothing. A target not reached within TARGET_TIMEOUT_STEPS is replaced by a new draw
  (no success; `info["target_timeouts"]` counts them), so one unreachable target does not end an episode's
  use.
- success: the tip within SUCCESS_TIP_M (2 cm) and the tool axis within SUCCESS_ANGLE_DEG (15 deg) of the
  target, both from the true pose; then a new target is drawn. `info["successes"]` counts them.
- end: truncated after max_steps (300) control steps; terminated when the tool is lost (centre farther than
  DROP_DISTANCE_M from where it settled, or no hand-tool contact for DROP_NO_CONTACT_STEPS steps).
- control: 30 Hz (the camera rate), one action = joint position targets moved by ACTION_SCALE_RAD * a,
  a in [-1, 1]^J, clipped to the joint limits; 17 physics steps of 1.96 ms per control step.
- observation (float32, ~unit scale): joint positions (normalised to [-1, 1] over the limits), joint
  velocities / 10, the current targets (normalised), fingertip contacts, the tool pose in the palm frame from
  the pose source (centre relative to the grasp centre / 5 cm, 6D rotation), its tip and axis, the target's
  tip and axis, and the tip and axis errors. Only the tool pose depends on the pose source
  (`kinefuse.control.pose_sources`: ground truth, ground truth plus noise, or a tracker).
- reward: progress of the tip distance (per cm) and of the axis angle (per 10 deg) toward the target,
  SUCCESS_BONUS per success, DROP_PENALTY when the tool is lost, GRASP_WARN_PENALTY per step on which only
  GRASP_MIN_FINGERS fingertips hold it (one more off and it falls), NO_CONTACT_PENALTY per step without any
  hand-tool contact (fingertips hovering near the tool), a small action cost.
- privileged=True appends the true pose's block to the observation, for an asymmetric actor-critic.
"""

from __future__ import annotations

import math
import os

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from kinefuse.errors import InputError
from kinefuse.geometry import small
from kinefuse.geometry.rot3 import angle_between_deg as _angle_deg
from kinefuse.geometry.rot3 import rigid_fit, rotvec_to_matrix
from kinefuse.geometry.rot3 import unit as _unit
from kinefuse.sim import constants as C

MAX_STEPS = 300
CONTROL_HZ = 30.0
SUBSTEPS = 17  # physics steps per control step: 1 / (30 Hz * 17) = 1.96 ms, as the data simulator
ACTION_SCALE_RAD = 0.05  # (rad) largest change of a joint target per control step (1.5 rad/s)
RELEASE_S = 1.0  # (s) hold still after the guide lets go, before the episode starts
SUCCESS_TIP_M = 0.02
SUCCESS_ANGLE_DEG = 15.0
TARGET_MIN_TIP_M = 0.025
TARGET_MIN_ANGLE_DEG = 18.0
TARGET_TRIES = 128
TARGET_TIMEOUT_STEPS = 60  # (control steps, 2 s) a target not reached by then is replaced (no success)
TARGET_MAX_DEG = 40.0  # (deg) largest rotation of a drawn target
TARGET_MAX_MOVE_M = 0.02  # (m) largest translation of a drawn target
TARGET_MAX_RESIDUAL_M = 0.005  # (m) fingertip IK error allowed for a target (half of SLIP_M)
TARGET_IK_ITERS = 6
TARGET_MAX_PENETRATION_M = 0.001  # (m) deepest a non-fingertip hand part may reach into the tool at a target
TARGET_IK_DAMPING = 0.01  # (m) damped least squares lambda
TARGET_MAX_SHIFT_M = 0.04  # (m) farthest a target's centre may be from where the tool settled
DROP_DISTANCE_M = 0.08  # (m) tool centre this far from where it settled: lost
DROP_NO_CONTACT_STEPS = 15
SUCCESS_BONUS = 10.0
DROP_PENALTY = 50.0
GRASP_WARN_PENALTY = 0.5  # per step with only GRASP_MIN_FINGERS fingertips holding
NO_CONTACT_PENALTY = 1.0  # per step without any hand-tool contact
ACTION_COST = 0.01
POS_SCALE_M = 0.05  # observation scale of positions
OBS_CLIP = 10.0  # observations are clipped to +-this
N_POSE_OBS = 28  # floats of the observation's tool-pose block (ToolTipReorientEnv._pose_block)
SETTLE_TRIES = 5
GRASP_MIN_FINGERS = 2
GRASP_REACH_M = 0.005  # (m) fingertip-to-tool surface distance within which a finger holds the tool
SLIP_M = 0.01  # (m) RMS fingertip fit residual above which the grasp slips (is re-taken)


def is_success(tip_error_m: float, axis_error_deg: float) -> bool:
    """Success: the tip within SUCCESS_TIP_M and the axis within SUCCESS_ANGLE_DEG of the target."""
    return bool(tip_error_m < SUCCESS_TIP_M and axis_error_deg < SUCCESS_ANGLE_DEG)


def env_tool(tool) -> tuple:
    """(Tool, its record or None) of the environment's `tool` argument (ToolTipReorientEnv's docstring).

    Raises:
        InputError: not a built-in name, a mesh file, a tool record nor a Tool (one line naming it).
    """
    from kinefuse.objects import TOOL_NAMES, Tool, get_tool, spec_record, tool_from_record, tool_record

    if isinstance(tool, Tool):
        builtin = tool.name in TOOL_NAMES and tool is get_tool(tool.name)
        return tool, (tool_record(tool) if builtin else None)
    if isinstance(tool, dict):
        return tool_from_record(tool, "tool"), tool
    if isinstance(tool, str | os.PathLike):
        from kinefuse.objects import check_tool_spec, resolve_tool

        spec = check_tool_spec(str(tool), "tool")
        return resolve_tool(spec), spec_record(spec)
    raise InputError(
        f"tool: expected a built-in name, a mesh file, a tool record or a Tool, got {type(tool).__name__}"
    )


class ToolTipReorientEnv(gym.Env):
    """The tool-tip reorientation task (module docstring).

    Args:
        pose_source: where the observed tool pose comes from: a spec string ("gt", "noise:CM,DEG",
            "tracker:CHECKPOINT") or a `kinefuse.control.pose_sources.PoseSource`.
        occlusion: synthetic occlusion ratio of the tool's image region, for a tracker pose source.
        tool: what `generate --objects` takes: a built-in tool name or a mesh file (.obj/.stl/.ply/.glb/.gltf,
            metres; `kinefuse.objects.resolve_tool`), a tool record (a run's config.json "tool_record" or a
            manifest's, `kinefuse.objects.tool_from_record`), or a `Tool`. `tool_record` keeps its record
            (None for a Tool object that is not a built-in), which a tracker pose source checks.
        hand_urdf: the hand's URDF (None: ours), or use `hand`.
        hand: a `HandSpec` (e.g. a run's, `kinefuse.hand.hand_from_record`); the action has one entry per
            joint. Not together with hand_urdf.
        max_steps: control steps per episode.
        render_mode: None or "rgb_array" (the wrist camera's colour image).
        image_size: (width, height) of rendered images (tracker input and render()).
        privileged: append the true pose's block to the observation (after the `n_actor_obs` entries the
            actor reads), for an asymmetric actor-critic whose critic sees the truth.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(CONTROL_HZ)}

    def __init__(
        self,
        pose_source="gt",
        occlusion: float = 0.0,
        tool="pencil",
        hand_urdf: str | None = None,
        max_steps: int = MAX_STEPS,
        render_mode: str | None = None,
        image_size: tuple[int, int] = (640, 480),
        privileged: bool = False,
        hand=None,
    ):
        from kinefuse.control.pose_sources import make_pose_source
        from kinefuse.hand import load_hand

        if render_mode not in (None, "rgb_array"):
            raise InputError(f"render_mode: must be None or 'rgb_array', got {render_mode!r}")
        if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
            raise InputError(f"max_steps: must be a positive int, got {max_steps!r}")
        self.render_mode = render_mode
        if hand is not None and hand_urdf is not None:
            raise InputError("hand / hand_urdf: give one of them, not both")
        if hand is not None and not hasattr(hand, "joint_names"):
            raise InputError(
                f"hand: expected a HandSpec (kinefuse.hand.load_hand), got {type(hand).__name__}"
            )
        self.hand = hand if hand is not None else load_hand(hand_urdf)
        self.tool, self.tool_record = env_tool(tool)
        self.max_steps = max_steps
        self.image_size = tuple(int(v) for v in image_size)
        self.pose_source = make_pose_source(pose_source, occlusion)
        self.control_hz = CONTROL_HZ  # read by the pose sources (the tracker's timestamps)
        self._dt = 1.0 / (CONTROL_HZ * SUBSTEPS)
        J = self.hand.n_joints
        self._J = J
        self._finger_joints = [
            np.array([self.hand.joint_names.index(j) for j in f.joints]) for f in self.hand.fingers
        ]
        self._tip_local = np.asarray(self.tool.tip_point, dtype=np.float64)
        self._axis_local = np.asarray(self.tool.axis, dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(J,), dtype=np.float32)
        self.privileged = bool(privileged)
        self.n_actor_obs = 3 * J + self.hand.n_fingers + N_POSE_OBS
        n_obs = self.n_actor_obs + (N_POSE_OBS if self.privileged else 0)
        self.observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, shape=(n_obs,), dtype=np.float32)
        self.scene = None
        self._renderer = None

    # ------------------------------------------------------------------------------------------- scene
    def _build(self, rng: np.random.Generator) -> None:
        from kinefuse.sim.haptics import HapticReader
        from kinefuse.sim.scene import build_scene

        self.close_renderer()
        w, h = self.image_size
        sc = build_scene(self.hand, self.tool, rng, occluders="none", width=w, height=h, timestep_s=self._dt)
        self.scene = sc
        self.model = sc.model
        self.data = mujoco.MjData(sc.model)
        self.reader = HapticReader(sc.model, self.hand)
        ng = sc.model.ngeom
        self._hand_mask = np.zeros(ng, bool)
        self._hand_mask[sc.hand_geoms] = True
        self._tool_mask = np.zeros(ng, bool)
        self._tool_mask[sc.tool_collision_geoms] = True
        self._lower, self._upper = self.hand.lower.copy(), self.hand.upper.copy()
        self._T_palm_world = np.linalg.inv(sc.T_world_palm)
        self._grasp_centre = sc.axes.grasp_centre_m.copy()
        self._cam_id = sc.model.camera(C.CAMERA).id
        self._fromto = np.zeros(6)
        self._tip_centres_col = np.stack([np.asarray(f.tip_centre_m, np.float64) for f in self.hand.fingers])[
            ..., None
        ]  # (F, 3, 1), for one stacked matmul
        self._tip_body_ids = np.asarray(sc.tip_bodies, dtype=np.intp)
        self._kin = mujoco.MjData(sc.model)  # scratch data for the target draw's kinematics
        self._jacp = np.zeros((3, sc.model.nv))
        self._ik_damping = TARGET_IK_DAMPING**2 * np.eye(3)
        self._ik_fingers = [
            (int(sc.tip_bodies[i]), sc.joint_dof[idx], sc.joint_qpos[idx], self._lower[idx], self._upper[idx])
            for i, idx in enumerate(self._finger_joints)
        ]
        self._holding = (None, -1.0, 0)  # (data, time, count) of the last _fingers_holding
        self._tip_mask = np.zeros(ng, bool)
        self._tip_mask[np.concatenate(sc.tip_geoms)] = True
        self._tool_qpos = int(sc.model.jnt_qposadr[sc.model.body_jntadr[sc.tool_body]])
        self._quat = np.zeros(4)

    @property
    def renderer(self):
        """The scene's RGB-D renderer (made on first use)."""
        if self._renderer is None:
            from kinefuse.sim.render import SceneRenderer

            w, h = self.image_size
            self._renderer = SceneRenderer(self.model, w, h, self.scene.tool_visual_geoms)
        return self._renderer

    def close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def close(self) -> None:
        self.close_renderer()
        self.pose_source.close()

    # ----------------------------------------------------------------------------------------- physics
    def _tips_world(self, data) -> np.ndarray:
        b = self._tip_body_ids
        return data.xpos[b] + np.matmul(data.xmat[b].reshape(-1, 3, 3), self._tip_centres_col)[..., 0]

    def _fingers_holding(self, data) -> int:
        """How many fingertips are within GRASP_REACH_M of the tool's surface (kept for the state it was
        counted in: the reward and the next step's grasp model ask for the same state)."""
        if self._holding[0] is data and self._holding[1] == data.time:
            return self._holding[2]
        n = self._count_holding(data)
        self._holding = (data, data.time, n)
        return n

    def _count_holding(self, data) -> int:
        sc, n = self.scene, 0
        for geoms in sc.tip_geoms:
            for g1 in geoms:
                if any(
                    mujoco.mj_geomDistance(self.model, data, int(g1), int(g2), GRASP_REACH_M, self._fromto)
                    < GRASP_REACH_M
                    for g2 in sc.tool_collision_geoms
                ):
                    n += 1
                    break
        return n

    def _take_grasp(self) -> None:
        """Anchor the fingertips in the tool frame (grasp model, module docstring)."""
        d, b = self.data, self.scene.tool_body
        R, p = d.xmat[b].reshape(3, 3), d.xpos[b]
        self._anchors = (self._tips_world(d) - p) @ R  # tool frame

    def _grasp_target(self) -> tuple[np.ndarray, np.ndarray] | None:
        """World pose the grasp pulls the tool to, or None when the grasp is not held."""
        d, b = self.data, self.scene.tool_body
        if self._fingers_holding(d) < GRASP_MIN_FINGERS:
            return None
        R, p = d.xmat[b].reshape(3, 3), d.xpos[b]
        dR, t, resid = self._kabsch(self._tips_world(d))
        if resid > SLIP_M:
            self._take_grasp()
            return p.copy(), R.copy()
        return dR @ p + t, dR @ R

    def _step_physics(self, n: int) -> None:
        from kinefuse.sim.motions import apply_guide

        m, d = self.model, self.data
        target = self._grasp_target()
        if target is None:
            d.xfrc_applied[:] = 0.0
        for _ in range(n):
            if target is not None:
                apply_guide(m, d, self.scene, *target)
            mujoco.mj_step(m, d)

    def _n_contacts(self, data=None) -> int:
        from kinefuse.sim.haptics import hand_tool_contacts

        return hand_tool_contacts(self.data if data is None else data, self._hand_mask, self._tool_mask)[1]

    def T_palm_tool(self, data=None) -> np.ndarray:
        """True 4x4 tool pose in the palm frame."""
        d = self.data if data is None else data
        b = self.scene.tool_body
        T = np.eye(4)
        T[:3, :3] = d.xmat[b].reshape(3, 3)
        T[:3, 3] = d.xpos[b]
        return self._T_palm_world @ T

    def T_cam_palm(self) -> np.ndarray:
        """4x4 palm pose in the (OpenCV) wrist camera frame."""
        from kinefuse.geometry import T_world_cam_from_mujoco

        d = self.data
        T_world_cam = np.asarray(
            T_world_cam_from_mujoco(d.cam_xpos[self._cam_id].copy(), d.cam_xmat[self._cam_id].copy()),
            dtype=np.float64,
        )
        return np.linalg.inv(T_world_cam) @ self.scene.T_world_palm

    def tip_and_axis(self, T_palm_tool: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tip point (m) and unit axis of the tool in the palm frame, for a tool pose in the palm frame."""
        return T_palm_tool[:3, :3] @ self._tip_local + T_palm_tool[:3, 3], T_palm_tool[
            :3, :3
        ] @ self._axis_local

    def _settle(self, rng: np.random.Generator) -> bool:
        from kinefuse.sim.motions import GuidedMotion

        sc, m, d = self.scene, self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[sc.joint_qpos] = sc.axes.q_start
        d.ctrl[sc.actuator_ids] = sc.axes.q_start
        mujoco.mj_forward(m, d)
        guide = GuidedMotion(sc, 1.0)
        guide.reset(rng)
        n = int(round(C.SETTLE_TIME_S / self._dt))
        for i in range(n):
            guide.step(m, d, (i - n) * self._dt)
            mujoco.mj_step(m, d)
        d.xfrc_applied[:] = 0.0
        self._take_grasp()
        p0 = d.xpos[sc.tool_body].copy()
        for _ in range(int(round(RELEASE_S * CONTROL_HZ))):
            self._step_physics(SUBSTEPS)
        held = (
            np.linalg.norm(d.xpos[sc.tool_body] - p0) < DROP_DISTANCE_M
            and self._fingers_holding(d) >= GRASP_MIN_FINGERS
        )
        return bool(held and np.all(np.isfinite(d.qpos)))

    # ------------------------------------------------------------------------------------------ target
    def _kabsch(self, B: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """The grasp model's fit: the rigid motion (dR, t) that takes the anchored fingertips (where they
        are on the tool now) to the fingertip centres B, and its RMS residual (m)."""
        d, b = self.data, self.scene.tool_body
        R, p = d.xmat[b].reshape(3, 3), d.xpos[b]
        return rigid_fit(self._anchors @ R.T + p, B)  # anchors now -> B

    def _finger_ik(self, kin, tips_goal: np.ndarray) -> None:
        """Damped least-squares IK of every finger on the scratch data `kin` toward the fingertip centres
        `tips_goal` (F, 3), within the joint limits; leaves `kin`'s kinematics at the posture reached."""
        m = self.model
        jacp = self._jacp
        for _ in range(TARGET_IK_ITERS):
            mujoco.mj_kinematics(m, kin)
            mujoco.mj_comPos(m, kin)
            tips = self._tips_world(kin)
            for i, (body, dofs, qa, lo, hi) in enumerate(self._ik_fingers):
                e = tips_goal[i] - tips[i]
                mujoco.mj_jac(m, kin, jacp, None, tips[i], body)
                Jf = jacp[:, dofs]
                dq = Jf.T @ small.solve(Jf @ Jf.T + self._ik_damping, e)
                kin.qpos[qa] = small.clip(kin.qpos[qa] + dq, lo, hi)
        mujoco.mj_kinematics(m, kin)

    def _blocked(self, kin, T_world_tool: np.ndarray) -> bool:
        """Whether, with the tool at T_world_tool, any hand geometry other than a fingertip penetrates it by
        more than TARGET_MAX_PENETRATION_M (on the scratch data `kin`, whose finger joints are set)."""
        m = self.model
        kin.qpos[self._tool_qpos : self._tool_qpos + 3] = T_world_tool[:3, 3]
        mujoco.mju_mat2Quat(self._quat, T_world_tool[:3, :3].ravel())
        kin.qpos[self._tool_qpos + 3 : self._tool_qpos + 7] = self._quat
        mujoco.mj_kinematics(m, kin)
        mujoco.mj_collision(m, kin)
        for c in kin.contact[: kin.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            if self._tool_mask[g1] == self._tool_mask[g2]:
                continue
            other = g2 if self._tool_mask[g1] else g1
            if not self._tip_mask[other] and c.dist < -TARGET_MAX_PENETRATION_M:
                return True
        return False

    def _target_score(self, T_world_tool: np.ndarray, tip0: np.ndarray, axis0: np.ndarray) -> float:
        """How far a tool pose is from (tip0, axis0) in units of the target's minimum distance (>= 1: far
        enough), and -inf when its centre leaves TARGET_MAX_SHIFT_M around where the tool settled."""
        T = self._T_palm_world @ T_world_tool
        if np.linalg.norm(T[:3, 3] - self._p_settled_palm) > TARGET_MAX_SHIFT_M:
            return -np.inf
        tip, axis = self.tip_and_axis(T)
        return max(
            float(np.linalg.norm(tip - tip0)) / TARGET_MIN_TIP_M,
            _angle_deg(axis, axis0) / TARGET_MIN_ANGLE_DEG,
        )

    def _draw_target(self) -> None:
        """A reachable target (module docstring), drawn from self.np_random: a random rigid motion of the
        grasped tool whose fingertip motion the fingers can follow (IK within the joint limits), by kinematics
        alone; `target_q` keeps the finger posture that reaches it."""
        sc, kin = self.scene, self._kin
        tip0, axis0 = self.tip_and_axis(self.T_palm_tool())
        b = sc.tool_body
        R, p = self.data.xmat[b].reshape(3, 3).copy(), self.data.xpos[b].copy()
        tips0 = self._anchors @ R.T + p  # where the grasp holds the fingertips on the tool now
        best = far_enough = None
        for _ in range(TARGET_TRIES):
            # a turn about an axis across the tool's (so the axis moves), up to TARGET_MAX_DEG, and a shift
            across = _unit(np.cross(R @ self._axis_local, self.np_random.normal(size=3)))
            rv = across * math.radians(self.np_random.uniform(0.5 * TARGET_MIN_ANGLE_DEG, TARGET_MAX_DEG))
            dp = _unit(self.np_random.normal(size=3)) * self.np_random.uniform(0, TARGET_MAX_MOVE_M)
            dR = rotvec_to_matrix(rv)
            T_world = np.eye(4)
            T_world[:3, :3], T_world[:3, 3] = dR @ R, p + dp
            if self._target_score(T_world, tip0, axis0) < 1.0:
                continue  # the asked motion is too small (or leaves the hand): no IK for it
            kin.qpos[:] = self.data.qpos
            self._finger_ik(kin, (tips0 - p) @ dR.T + p + dp)
            # the target is where the grasp model takes the tool for the posture the IK reached
            dR, t, resid = self._kabsch(self._tips_world(kin))
            if resid > TARGET_MAX_RESIDUAL_M:
                continue  # the fingers would not move the tool together: the grasp would slip
            T_world[:3, :3], T_world[:3, 3] = dR @ R, dR @ p + t
            if self._target_score(T_world, tip0, axis0) < 1.0:
                continue  # what the fingers reach is too near
            tip, axis = self.tip_and_axis(self._T_palm_world @ T_world)
            far_enough = far_enough or (tip, axis, kin.qpos[sc.joint_qpos].copy())
            if self._blocked(kin, T_world):
                continue  # a finger's link or the palm would be in the tool's way
            best = (tip, axis, kin.qpos[sc.joint_qpos].copy())
            break
        if best is None:  # nothing reachable drawn: back to where the episode started (it was reached) ...
            self.target_fallbacks += 1
            tip, axis = self.tip_and_axis(self._T_settled)
            start_far = self._target_score(sc.T_world_palm @ self._T_settled, tip0, axis0) >= 1.0
            best = (tip, axis, self._q_settled.copy()) if start_far or far_enough is None else far_enough
            # ... unless that is already near: then the first far-enough draw, reachable or not
        self.target_tip, self.target_axis, self.target_q = best
        self._prev_err = None
        self._target_steps = 0

    def errors(self) -> tuple[float, float]:
        """(tip distance m, axis angle deg) of the true pose to the target."""
        tip, axis = self.tip_and_axis(self.T_palm_tool())
        return float(np.linalg.norm(tip - self.target_tip)), _angle_deg(axis, self.target_axis)

    # ------------------------------------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        for _ in range(SETTLE_TRIES):
            scene_seed = int(self.np_random.integers(2**31))
            self._build(np.random.default_rng(scene_seed))
            if self._settle(np.random.default_rng(scene_seed + 1)):
                break
        else:
            raise RuntimeError("ToolTipReorient: the tool fell out of the hand in every settle try")
        self._p_settled = self.data.xpos[self.scene.tool_body].copy()
        self._T_settled = self.T_palm_tool()
        self._p_settled_palm = self._T_settled[:3, 3].copy()
        self._q_settled = self.data.qpos[self.scene.joint_qpos].copy()
        self._steps = 0
        self.target_fallbacks = 0
        self.target_timeouts = 0
        self._no_contact = 0
        self.successes = 0
        self._draw_target()
        self.pose_source.reset(self, int(self.np_random.integers(2**31)))
        self._T_est = self.pose_source.estimate(self)
        return self._obs(), self._info()

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (self._J,) or not np.all(np.isfinite(a)):
            raise InputError(f"action: expected {self._J} finite values, got shape {a.shape}")
        a = np.clip(a, -1.0, 1.0)
        sc, d = self.scene, self.data
        d.ctrl[sc.actuator_ids] = np.clip(
            d.ctrl[sc.actuator_ids] + ACTION_SCALE_RAD * a, self._lower, self._upper
        )
        if self._prev_err is None:
            self._prev_err = self.errors()
        self._step_physics(SUBSTEPS)
        self._steps += 1
        self._no_contact = self._no_contact + 1 if self._n_contacts() == 0 else 0
        dtip, dang = self.errors()
        reward = (self._prev_err[0] - dtip) / 0.01 + (self._prev_err[1] - dang) / 10.0
        reward -= ACTION_COST * float(np.mean(a * a))
        if self._fingers_holding(d) <= GRASP_MIN_FINGERS:
            reward -= GRASP_WARN_PENALTY  # one more finger off and the tool falls
        if self._no_contact:  # hovering fingertips hold nothing: DROP_NO_CONTACT_STEPS of it is lost
            reward -= NO_CONTACT_PENALTY
        self._prev_err = (dtip, dang)
        success = is_success(dtip, dang)
        far = float(np.linalg.norm(d.xpos[sc.tool_body] - self._p_settled))
        lost = far > DROP_DISTANCE_M or self._no_contact >= DROP_NO_CONTACT_STEPS
        if not np.all(np.isfinite(d.qpos)):
            lost = True
        if success:
            reward += SUCCESS_BONUS
            self.successes += 1
        if lost:
            reward -= DROP_PENALTY
        self._target_steps += 1
        timed_out = self._target_steps >= TARGET_TIMEOUT_STEPS
        if (success or timed_out) and not lost:
            self.target_timeouts += int(timed_out and not success)
            self._draw_target()
        self._T_est = self.pose_source.estimate(self) if not lost else self._T_est
        truncated = self._steps >= self.max_steps and not lost
        info = self._info()
        info["is_success"] = bool(success)
        info["lost"] = bool(lost)
        return self._obs(), float(reward), bool(lost), bool(truncated), info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        mujoco.mj_forward(self.model, self.data)
        return self.renderer.render(self.data).rgb

    # ----------------------------------------------------------------------------------------- helpers
    def _info(self) -> dict:
        dtip, dang = self.errors()
        T_true = self.T_palm_tool()
        est_err = (
            float(np.linalg.norm(self._T_est[:3, 3] - T_true[:3, 3])) if self._T_est is not None else 0.0
        )
        return {
            "successes": self.successes,
            "tip_error_m": dtip,
            "axis_error_deg": dang,
            "pose_error_m": est_err,
            "pose_error_deg": _angle_deg(self.tip_and_axis(self._T_est)[1], self.tip_and_axis(T_true)[1])
            if self._T_est is not None
            else 0.0,
            "steps": self._steps,
            "target_fallbacks": self.target_fallbacks,
            "target_timeouts": self.target_timeouts,
        }

    def _pose_block(self, T: np.ndarray) -> list[np.ndarray]:
        """The observation's tool-pose part for a tool pose T in the palm frame (N_POSE_OBS floats)."""
        tip, axis = self.tip_and_axis(T)
        return [
            (T[:3, 3] - self._grasp_centre) / POS_SCALE_M,
            T[:3, :2].T.reshape(-1),
            (tip - self._grasp_centre) / POS_SCALE_M,
            axis,
            (self.target_tip - self._grasp_centre) / POS_SCALE_M,
            self.target_axis,
            (self.target_tip - tip) / POS_SCALE_M,
            np.cross(axis, self.target_axis),
            [float(np.dot(axis, self.target_axis))],
        ]

    def _obs(self) -> np.ndarray:
        sc, d = self.scene, self.data
        span = self._upper - self._lower
        q = d.qpos[sc.joint_qpos]
        qd = d.qvel[sc.joint_dof]
        ctrl = d.ctrl[sc.actuator_ids]
        contact = np.zeros(self.hand.n_fingers)
        h = self.reader.read(d)
        for i, idx in enumerate(self._finger_joints):
            contact[i] = float(h.contact[idx].max())
        parts = [
            2.0 * (q - self._lower) / span - 1.0,
            np.clip(qd / 10.0, -5.0, 5.0),
            2.0 * (ctrl - self._lower) / span - 1.0,
            contact,
            *self._pose_block(self._T_est),
        ]
        if self.privileged:  # the critic's extra: the true pose (the actor never sees it)
            parts += self._pose_block(self.T_palm_tool())
        return np.clip(np.concatenate(parts), -OBS_CLIP, OBS_CLIP).astype(np.float32)


def register() -> None:
    """Register `kinefuse/ToolTipReorient-v0` with gymnasium (idempotent)."""
    if "kinefuse/ToolTipReorient-v0" not in gym.registry:
        gym.register(
            id="kinefuse/ToolTipReorient-v0",
            entry_point="kinefuse.control.env:ToolTipReorientEnv",
            max_episode_steps=None,
        )
