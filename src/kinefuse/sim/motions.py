"""Motion sources: what moves the hand and the tool during an episode. A registry, `MOTIONS`.

A motion source is a class built with `(scene, duration_s)` that has
- `reset(rng)`: draw this episode's motion (same generator state -> same motion);
- `step(model, data, t)`: called before every physics step with t = time since frame 0, s (negative during the
  grasp-closing phase before frame 0); writes `data.ctrl` (hand position targets, rad) and may write
  `data.xfrc_applied`;
- `describe() -> dict`: JSON-able parameters of the drawn motion (episode attributes). Adding a source (e.g. a
  learned policy) is one class and one line in MOTIONS.

"guided" (docs/simulation.md): a compliant guide drives the tool along a smooth random SE(3) trajectory while
the fingers keep it in a grasp.
- Trajectory: waypoints every SEGMENT_S = 5/3 s (3 per 5 s, whatever the episode length, so the speed is the
  same in short and long episodes), min-jerk interpolation of a world
  rotation vector r(t) and translation p(t) about the initial pose: R_des = exp(r) R_0, p_des = p_0 + p(t).
  Rotation waypoints combine a spin about the grasp normal (uniform +-SPIN_MAX_DEG), a roll about the tool's
  initial axis (+-ROLL_MAX_DEG) and a tilt about the finger axis (+-TILT_MAX_DEG); in each group of 3
  waypoints one (random) is rescaled to a magnitude in PEAK_DEG, so the largest angular displacement of a
  150-frame episode is large.
- Guide: a wrench on the tool, an acceleration-level PD toward the trajectory (natural frequency GUIDE_OMEGA,
  critically damped, scaled by the tool's mass and world inertia so it is stable for any tool), clipped to
  GUIDE_FORCE_MAX_N and GUIDE_TORQUE_MAX_NM: the guide cannot crush the tool into the hand. Part of the weight
  is carried by body gravity compensation (scene).
- Fingers: every FINGER_IK_EVERY steps, each fingertip aims at the nearest tool surface point (MuJoCo
  mj_geomDistance) moved with the desired tool motion (T_des T_actual^-1), pressed SQUEEZE_RANGE_M into the
  surface; one damped-least-squares IK step on the fingertip Jacobian (mj_jac) gives the position targets,
  with a weak null-space pull to the pre-grasp posture. With the compliant position actuators this presses the
  tip on the tool with roughly kp / L^2 * squeeze ~ 0.5 N, so joint angles, contacts and forces follow the
  tool.

"held" (docs/simulation.md, "Motion source held"): from frame 0 the fingers alone hold the tool's full weight
and move it; nothing else acts on the tool (no wrench, body gravity compensation 0).
- Grasp (at construction, deterministic per scene): the thumb and the main finger nearest it pinch the tool
  from opposite sides of the grasp's finger axis, 0-10 deg below the tool's axis; the next main finger rests
  under the tool 3-5 cm along it as a support; the others open. The pinch's place on the tool is as near the
  tool's centre of mass as a grid search of damped-least-squares IK at the start pose can reach
  (HELD_COM_WEIGHT trades distance from the centre of mass against IK error).
- Hand-over, HELD_SETTLE_S = 1 s before frame 0, not recorded: the guide of "guided" (apply_guide, <= 2 N,
  0.15 N m) with the scene's gravity compensation slides the tool up to HELD_SHIFT_MAX_M along its start axis
  in the first HELD_SLIDE_S so that the pinch lands at the reachable place, while the fingertips wait 2 cm off
  the surface; they close over 0.3 s to a squeeze of 6-9 mm (support 1-3 mm), then the guide and the gravity
  compensation ramp linearly to 0 over the last HELD_RELEASE_S = 0.4 s. From frame 0 both are exactly 0.
- Motion: waypoints every SEGMENT_S, min-jerk: the pinch-and-support frame spins +-10 deg about world z,
  tilts +-5 deg about the pinch line and translates +-3 mm per axis, and the thumb and the index stroke
  tangentially in opposite directions by up to +-8 mm (shortened to what both reach) to roll the tool
  between them. Fingertip goals are world points of that frame; one damped-least-squares IK step every
  FINGER_IK_EVERY steps gives the position targets. The tool moves only through the finger contacts.
- Its own statistics and drop rule (`on_frame`, called by the episode loop after every frame): the number of
  fingertips on the tool itself (tip-link-to-tool contacts above HELD_TOOL_CONTACT_N; the touch sensors also
  read fingertip-on-fingertip contact) is recorded per frame in describe()["tool_fingertips"], and the
  episode counts as dropped once no fingertip was on the tool for HELD_DROP_FRAMES frames (besides the
  episode loop's own checks).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from kinefuse.errors import InputError
from kinefuse.geometry.rot3 import matrix_to_rotvec, norm3, rotvec_to_matrix
from kinefuse.geometry.small import inv as _inv

N_WAYPOINTS = 3  # waypoints per group; one of each group is a peak
SEGMENT_S = 5.0 / 3.0  # (s) time between waypoints, whatever the episode length (realistic speed)
SPIN_MAX_DEG = 100.0  # (deg) spin about the grasp normal, per waypoint
ROLL_MAX_DEG = 90.0  # (deg) roll about the tool's initial axis
TILT_MAX_DEG = 20.0  # (deg) tilt about the finger axis
PEAK_DEG = (75.0, 110.0)  # (deg) magnitude of the largest waypoint rotation
TRANSLATION_MAX_M = (0.03, 0.03, 0.015)  # (m) per world axis (x lateral, y finger, z normal up), uniform +-
GUIDE_OMEGA_RAD_S = 80.0  # (rad/s) guide PD natural frequency (higher: chatter, deeper contacts)
GUIDE_FORCE_MAX_N = 2.0  # (N)
GUIDE_TORQUE_MAX_NM = 0.15  # (N m)
SQUEEZE_RANGE_M = (0.004, 0.008)  # (m) fingertip target depth into the tool surface, per finger and episode
IK_DAMPING_M = 0.01  # (m) damped least squares lambda
IK_MAX_STEP_M = 0.02  # (m) largest fingertip target offset per IK step
NULL_PULL = 0.05  # null-space gain toward the pre-grasp posture
FINGER_IK_EVERY = 2  # physics steps between finger IK updates
GEOM_DISTANCE_MAX_M = 0.2  # (m) search radius of mj_geomDistance


def _min_jerk(tau: float) -> tuple[float, float]:
    """Min-jerk profile s(tau) and ds/dtau on [0, 1]."""
    tau = min(max(tau, 0.0), 1.0)
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    ds = 30.0 * tau * tau * (1.0 - tau) ** 2
    return s, ds


def _duration(duration_s) -> float:
    """A motion's episode duration (s), refused unless finite and > 0."""
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise InputError(f"duration_s: must be > 0, got {duration_s!r}")
    return float(duration_s)


def _segment(t: float, n: int) -> tuple[int, float]:
    """The waypoint segment k in [0, n) of time t (s) and the phase tau in [0, 1] within it (segments of
    SEGMENT_S; before the first and after the last, its start and end)."""
    seg = SEGMENT_S
    if t <= 0.0:
        return 0, 0.0
    if t >= n * seg:
        return n - 1, 1.0
    k = min(int(t // seg), n - 1)
    return k, (t - k * seg) / seg


def _clip_norm(v: np.ndarray, vmax: float) -> np.ndarray:
    n = norm3(v)
    return v * (vmax / n) if n > vmax else v


def apply_guide(model, data, scene, p_des, R_des, v_des=None, w_des=None):
    """Write the guide's wrench on the tool into `data.xfrc_applied` (module docstring: an acceleration-level
    PD toward the world pose (p_des, R_des) with velocities (v_des, w_des; None = 0), scaled by the tool's
    mass and world inertia, clipped to GUIDE_FORCE_MAX_N / GUIDE_TORQUE_MAX_NM). Returns the tool's (p, R)."""
    v_des = np.zeros(3) if v_des is None else v_des
    w_des = np.zeros(3) if w_des is None else w_des
    b = scene.tool_body
    p = data.xpos[b].copy()
    R = data.xmat[b].reshape(3, 3).copy()
    v = data.qvel[scene.tool_dof : scene.tool_dof + 3]
    w = R @ data.qvel[scene.tool_dof + 3 : scene.tool_dof + 6]
    om = GUIDE_OMEGA_RAD_S
    a_lin = om * om * (p_des - p) + 2.0 * om * (v_des - v)
    e_rot = matrix_to_rotvec(R_des @ R.T)
    a_ang = om * om * e_rot + 2.0 * om * (w_des - w)
    Ri = data.ximat[b].reshape(3, 3)
    I_world = (Ri * model.body_inertia[b]) @ Ri.T  # Ri @ diag(I) @ Ri.T
    force = _clip_norm(float(model.body_subtreemass[b]) * a_lin, GUIDE_FORCE_MAX_N)
    torque = _clip_norm(I_world @ a_ang, GUIDE_TORQUE_MAX_NM)
    data.xfrc_applied[b, :3] = force
    data.xfrc_applied[b, 3:] = torque
    return p, R


class GuidedMotion:
    """Compliant guide on the tool plus fingertip IK that keeps the grasp (module docstring)."""

    name = "guided"

    def __init__(self, scene, duration_s: float):
        self.scene = scene
        self.duration_s = _duration(duration_s)
        m = scene.model
        hand = scene.hand
        self._p0 = scene.T_world_tool0[:3, 3].copy()
        self._R0 = scene.T_world_tool0[:3, :3].copy()
        Rwp = scene.T_world_palm[:3, :3]
        self._normal_w = Rwp @ scene.axes.normal
        self._finger_w = Rwp @ scene.axes.finger
        self._tool_axis_w = self._R0[:, 2].copy()
        self._lower = hand.lower.copy()
        self._upper = hand.upper.copy()
        self._q_pre = scene.axes.q_pregrasp.copy()
        self._slices = hand.finger_slices()
        self._tip_centre_local = [np.asarray(f.tip_centre_m, dtype=np.float64) for f in hand.fingers]
        self._tip_radius = np.array([f.tip_radius for f in hand.fingers])
        self._jacp = np.zeros((3, m.nv))
        self._fromto = np.zeros(6)
        self._targets = self._q_pre.copy()
        self._step_count = 0
        # per finger, what _finger_ik needs that does not change during the episode
        self._ik_fingers = [
            (
                i,
                sl,
                int(scene.tip_bodies[i]),
                [int(g) for g in scene.tip_geoms[i]],
                scene.joint_dof[sl],
                np.eye(len(scene.joint_dof[sl])),
            )
            for i, sl in enumerate(self._slices)
        ]
        self._tool_geoms = [int(g) for g in scene.tool_collision_geoms]
        self._damping_eye = IK_DAMPING_M**2 * np.eye(3)
        self.reset(np.random.default_rng(0))

    # ------------------------------------------------------------------------------------------- trajectory
    def reset(self, rng: np.random.Generator) -> None:
        """Draw the waypoints and per-finger squeeze depths."""
        lateral_w = self._tool_axis_w
        n_groups = max(1, math.ceil(self.duration_s / (N_WAYPOINTS * SEGMENT_S) - 1e-9))
        n = N_WAYPOINTS * n_groups
        rot = []
        for _ in range(n):
            spin, roll, tilt = np.radians(
                rng.uniform(-1.0, 1.0, size=3) * [SPIN_MAX_DEG, ROLL_MAX_DEG, TILT_MAX_DEG]
            )
            rot.append(spin * self._normal_w + roll * lateral_w + tilt * self._finger_w)
        rot = np.array(rot)
        for g in range(n_groups):
            peak = g * N_WAYPOINTS + int(rng.integers(N_WAYPOINTS))
            mag = np.radians(rng.uniform(*PEAK_DEG))
            rot[peak] *= mag / max(float(np.linalg.norm(rot[peak])), 1e-9)
        trans = rng.uniform(-1.0, 1.0, size=(n, 3)) * np.asarray(TRANSLATION_MAX_M)
        trans[:, 2] = np.abs(trans[:, 2])  # never toward the palm (world -z)
        self._rot_wp = np.vstack([np.zeros(3), rot])
        self._trans_wp = np.vstack([np.zeros(3), trans])
        self._squeeze = rng.uniform(*SQUEEZE_RANGE_M, size=len(self._slices))
        self._targets = self.scene.axes.q_start.copy()
        self._step_count = 0

    def describe(self) -> dict:
        return {
            "name": self.name,
            "waypoint_rotvec_world_rad": self._rot_wp.tolist(),
            "waypoint_translation_world_m": self._trans_wp.tolist(),
            "squeeze_m": self._squeeze.tolist(),
            "duration_s": self.duration_s,
        }

    def desired(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Desired tool pose and velocity at time t (s): p (3,) m, R (3, 3), v (3,) m/s, w (3,) rad/s
        (world)."""
        seg = SEGMENT_S
        n = len(self._rot_wp) - 1
        k, tau = _segment(t, n)
        s, ds = _min_jerk(tau)
        if t <= 0.0 or t >= n * seg:
            ds = 0.0
        dr = self._rot_wp[k + 1] - self._rot_wp[k]
        dp = self._trans_wp[k + 1] - self._trans_wp[k]
        r = self._rot_wp[k] + s * dr
        p = self._p0 + self._trans_wp[k] + s * dp
        return p, rotvec_to_matrix(r) @ self._R0, dp * ds / seg, dr * ds / seg

    # --------------------------------------------------------------------------------------------- control
    def step(self, model: mujoco.MjModel, data: mujoco.MjData, t: float) -> None:
        sc = self.scene
        p_des, R_des, v_des, w_des = self.desired(t)
        p, R = apply_guide(model, data, sc, p_des, R_des, v_des, w_des)

        if self._step_count % FINGER_IK_EVERY == 0:
            self._finger_ik(model, data, p, R, p_des, R_des)
        self._step_count += 1
        data.ctrl[sc.actuator_ids] = self._targets

    def _finger_ik(self, model, data, p, R, p_des, R_des) -> None:
        sc = self.scene
        R_move = R_des @ R.T
        q_all = data.qpos[sc.joint_qpos]
        fromto, tool_geoms = self._fromto, self._tool_geoms
        geom_distance = mujoco.mj_geomDistance
        for i, sl, body, tip_geoms, dofs, eye_dofs in self._ik_fingers:
            c = data.xpos[body] + data.xmat[body].reshape(3, 3) @ self._tip_centre_local[i]
            best, p_tool = np.inf, None
            for g1 in tip_geoms:
                for g2 in tool_geoms:
                    dist = geom_distance(model, data, g1, g2, GEOM_DISTANCE_MAX_M, fromto)
                    if dist < best:
                        best, p_tool = dist, fromto[3:].copy()
            if p_tool is None or best >= GEOM_DISTANCE_MAX_M:
                target = p
            else:
                n = c - p_tool
                nn = norm3(n)
                n = n / nn if nn > 1e-9 else (c - p) / max(norm3(c - p), 1e-9)
                target = p_tool + n * (self._tip_radius[i] - self._squeeze[i])
            target = R_move @ (target - p) + p_des
            e = _clip_norm(target - c, IK_MAX_STEP_M)
            mujoco.mj_jac(model, data, self._jacp, None, c, body)
            Jf = self._jacp[:, dofs]
            A = Jf @ Jf.T + self._damping_eye
            J_pinv = Jf.T @ _inv(A)
            q = q_all[sl]
            dq = J_pinv @ e
            dq += NULL_PULL * (eye_dofs - J_pinv @ Jf) @ (self._q_pre[sl] - q)
            self._targets[sl] = np.clip(q + dq, self._lower[sl], self._upper[sl])


MOTIONS: dict[str, type] = {"guided": GuidedMotion}


def make_motion(name: str, scene, duration_s: float):
    """The motion source `name` of MOTIONS for `scene` (episode duration `duration_s`)."""
    if name not in MOTIONS:
        raise InputError(f"motion: unknown motion {name!r} (choose from {sorted(MOTIONS)})")
    return MOTIONS[name](scene, duration_s)


# --------------------------------------------------------------------------------------------------- held
HELD_SETTLE_S = 1.0  # (s) hand-over before frame 0 (replaces SETTLE_TIME_S for this motion)
HELD_RELEASE_S = 0.4  # (s) last part of the hand-over: guide and gravity compensation ramp to 0
HELD_TILTS_DEG = (0.0, 5.0, 10.0)  # pinch tilts tried by the grasp search
HELD_SUPPORT_DEG = (50.0, 70.0, 90.0)  # middle-finger support directions tried (deg below the pinch line)
HELD_SUPPORT_GAP_M = (0.03, 0.04, 0.05)  # (m) support this far along the tool from the pinch
HELD_AXIAL_STEP_M = 0.01  # (m) grid of pinch positions along the tool
HELD_AXIAL_MARGIN_M = 0.015  # (m) pinch at least this far from the tool's ends
HELD_SQUEEZE_RANGE_M = (0.006, 0.009)  # (m) pinch target depth into the tool, per finger and episode
HELD_SUPPORT_SQUEEZE_M = (0.001, 0.003)  # (m) support target depth
HELD_SPIN_MAX_DEG = 10.0  # (deg) spin of the tripod about world z, per waypoint
HELD_TILT_MAX_DEG = 5.0  # (deg) tilt of the tripod about the pinch line
HELD_ROLL_STROKE_M = 0.008  # (m) opposite tangential strokes of thumb and index (rolls the tool)
HELD_TRANSLATION_MAX_M = (0.003, 0.003, 0.003)  # (m) tripod translation per world axis
HELD_SYNTH_ITERS = 80
HELD_REACH_TOL_M = 0.001  # (m) IK error below which a fingertip goal counts as reachable
HELD_SUPPORT_GAIN = (
    0.0  # (off) support finger pushed this many times the tool's pitch error (m) past its goal
)
HELD_SUPPORT_FEEDBACK_MAX_M = 0.01  # (m) largest pitch error the support corrects
HELD_RADIUS_BAND_M = 0.01  # (m) axial band in which the tool's local radius is measured
HELD_CARRY_GAIN = 0.0  # (off) pinch pushed this many times its tracking error past the plan (feedback)
HELD_APPROACH_M = 0.02  # (m) extra clearance of the closing fingertips early in the hand-over
HELD_APPROACH_S = 0.3  # (s) closing time from that clearance to the squeeze
HELD_SHIFT_MAX_M = 0.09  # (m) largest slide of the tool along its axis during the hand-over (grip at its CoM)
HELD_SLIDE_S = 0.25  # (s) the slide, at the start of the hand-over while the fingers are still open
HELD_COM_WEIGHT = 0.2  # grasp search cost per m of pinch distance from the tool's centre of mass
HELD_DROP_FRAMES = 15  # frames with no fingertip on the tool: dropped (the motion's own drop rule)
HELD_TOOL_CONTACT_N = 0.005  # (N) normal force above which a fingertip counts as on the tool (pencil ~0.03 N)


class HeldMotion:
    """The fingers hold the tool's full weight (pinch at its centre of mass plus a support) and move it
    through their contacts; no wrench and no gravity compensation on the tool from frame 0; a 1 s hand-over
    guide (<= 2 N, 0.15 N m) before frame 0 (module docstring, "held")."""

    name = "held"
    settle_s = HELD_SETTLE_S

    def __init__(self, scene, duration_s: float):
        self.scene = scene
        self.duration_s = _duration(duration_s)
        m = scene.model
        hand = scene.hand
        if hand.n_fingers < 3 or not scene.axes.main_fingers.any():
            raise InputError("motion 'held': needs a hand with a thumb and two fingers")
        self._gravcomp0 = float(m.body_gravcomp[scene.tool_body])
        self._p0 = scene.T_world_tool0[:3, 3].copy()
        self._R0 = scene.T_world_tool0[:3, :3].copy()
        self._axis = self._R0[:, 2].copy()
        self._lower = hand.lower.copy()
        self._upper = hand.upper.copy()
        self._slices = hand.finger_slices()
        self._thumb = int(np.flatnonzero(~scene.axes.main_fingers)[0])
        main = [int(i) for i in np.flatnonzero(scene.axes.main_fingers)]
        self._tip_radius = np.array([f.tip_radius for f in hand.fingers])
        verts = np.asarray(scene.tool.mesh.vertices, dtype=np.float64)
        self._vert_r = np.linalg.norm(verts[:, :2], axis=1)
        self._vert_z = verts[:, 2].copy()
        self._tool_z = (float(verts[:, 2].min()), float(verts[:, 2].max()))
        self._com_z = float(m.body_ipos[scene.tool_body][2])  # the tool's centre of mass on its axis (tool z)
        self._p_start = self._p0.copy()
        self._jacp = np.zeros((3, m.nv))
        self._scratch = mujoco.MjData(m)
        self._damping_eye = IK_DAMPING_M**2 * np.eye(3)
        self._fingers_main = main
        self._tool_geoms = {int(g) for g in scene.tool_collision_geoms}
        self._tip_geom_finger = {int(g): i for i, gs in enumerate(scene.tip_geoms) for g in gs}
        self._force6 = np.zeros(6)
        self._synthesise()
        self.reset(np.random.default_rng(0))

    # ------------------------------------------------------------------------------------- grasp search
    def _ik(self, goals: dict, q0: np.ndarray) -> tuple[np.ndarray, dict]:
        """Damped least-squares IK of the fingertip centres in `goals` {finger: world point} from q0."""
        sc, m, dd = self.scene, self.scene.model, self._scratch
        dd.qpos[:] = 0.0
        dd.qpos[sc.tool_qpos : sc.tool_qpos + 3] = self._p0
        q = q0.copy()
        for _ in range(HELD_SYNTH_ITERS):
            dd.qpos[sc.joint_qpos] = q
            mujoco.mj_kinematics(m, dd)
            mujoco.mj_comPos(m, dd)
            for i, g in goals.items():
                b = int(sc.tip_bodies[i])
                e = g - dd.xpos[b]
                mujoco.mj_jac(m, dd, self._jacp, None, dd.xpos[b], b)
                J = self._jacp[:, sc.joint_dof[self._slices[i]]]
                dq = J.T @ np.linalg.solve(J @ J.T + self._damping_eye, e)
                sl = self._slices[i]
                q[sl] = np.clip(q[sl] + dq, self._lower[sl], self._upper[sl])
        dd.qpos[sc.joint_qpos] = q
        mujoco.mj_kinematics(m, dd)
        err = {i: float(norm3(g - dd.xpos[int(sc.tip_bodies[i])])) for i, g in goals.items()}
        return q, err

    def _dir(self, side_w: np.ndarray, below_deg: float) -> np.ndarray:
        """Unit direction across the tool axis: `side_w` turned `below_deg` toward world -z."""
        a = math.radians(below_deg)
        v = math.cos(a) * side_w - math.sin(a) * np.array([0.0, 0.0, 1.0])
        v = v - np.dot(v, self._axis) * self._axis
        return v / norm3(v)

    def _synthesise(self) -> None:
        """Tripod at the initial tool pose: thumb and the index finger pinch the tool from opposite sides of
        the grasp's finger axis, both HELD tilt below the axis, and the middle finger supports it from below
        between the pinch and the tool's centre; the pinch position along the tool and the tilts are the
        reachable ones (smallest IK error) of a small grid."""
        sc = self.scene
        finger_w = sc.T_world_palm[:3, :3] @ sc.axes.finger
        side = finger_w - np.dot(finger_w, self._axis) * self._axis
        side = side / norm3(side)
        index, support = self._fingers_main[0], self._fingers_main[1]
        # index: the main finger nearest the thumb at the pre-grasp
        tips = sc.axes.main_tips_m
        thumb_pre = np.asarray(sc.hand.tip_positions(sc.axes.q_pregrasp))[self._thumb]
        order = np.argsort(np.linalg.norm(tips - thumb_pre, axis=1))
        index, support = self._fingers_main[int(order[0])], self._fingers_main[int(order[1])]
        lo, hi = self._tool_z[0] + HELD_AXIAL_MARGIN_M, self._tool_z[1] - HELD_AXIAL_MARGIN_M
        q_pre = sc.axes.q_pregrasp
        sq = HELD_SQUEEZE_RANGE_M[1]  # the fingertips must reach their deepest squeeze
        # the pinch on the tool: as near its centre of mass as the grid of world pinch points allows, the tool
        # sliding along its start axis by (world pinch point - pinch on the tool) during the hand-over
        com = float(min(max(self._com_z, lo), hi))
        best, solved = None, {}
        grid = np.arange(lo, hi + 1e-9, HELD_AXIAL_STEP_M)
        for w in grid:  # world pinch point (start axis coordinate)
            for a in grid[np.abs(grid - w) <= HELD_SHIFT_MAX_M + 1e-9]:  # pinch on the tool (tool z)
                r = self._radius_at(a)
                for tilt in HELD_TILTS_DEG:
                    key = (round(float(w), 4), round(r, 4), tilt)
                    if key not in solved:
                        c = self._p0 + w * self._axis
                        goals = {
                            self._thumb: c
                            + self._dir(-side, tilt) * (r + self._tip_radius[self._thumb] - sq),
                            index: c + self._dir(side, tilt) * (r + self._tip_radius[index] - sq),
                        }
                        solved[key] = (*self._ik(goals, q_pre), goals)
                    q, err, goals = solved[key]
                    e = max(err.values())
                    cost = e + 10.0 * max(0.0, e - HELD_REACH_TOL_M) + HELD_COM_WEIGHT * abs(a - com)
                    if best is None or cost < best[0]:
                        best = (cost, float(w), float(a), float(tilt), q, goals)
        _, w, a, tilt, q, goals = best
        self._shift = w - a
        self._p0 = self._p0 + self._shift * self._axis  # the tool's pose at the end of the slide
        toward = -1.0 if a > self._com_z else 1.0  # the support lies across the centre of mass from the pinch
        best_s = None
        for gap in HELD_SUPPORT_GAP_M:
            for below in HELD_SUPPORT_DEG:
                for sgn in (toward, -toward):
                    z_s = a + sgn * gap
                    if not lo <= z_s <= hi:
                        continue
                    g = self._p0 + z_s * self._axis
                    g = g + self._dir(side, below) * (self._radius_at(z_s) + self._tip_radius[support])
                    qs, err = self._ik({support: g}, q_pre)
                    if best_s is None or err[support] < best_s[0]:
                        best_s = (err[support], gap, below, qs, g, sgn)
        err_s, gap, below, qs, g_s, toward = best_s
        q[self._slices[support]] = qs[self._slices[support]]
        for i in range(len(self._slices)):
            if i not in (self._thumb, index, support):
                q[self._slices[i]] = sc.axes.q_open[self._slices[i]]
        self._index, self._support = index, support
        self._q_grasp = q
        self._pinch_axial, self._pinch_tilt_deg = a, tilt
        self._support_gap, self._support_deg, self._support_err = gap, below, err_s
        self._pinch_err = max(self._ik(goals, q_pre)[1].values())
        self._centre0 = self._p0 + a * self._axis  # pinch centre on the tool axis (world)
        # contact directions (centre -> fingertip centre) and the support point, world at the start
        self._n0 = {
            self._thumb: self._dir(-side, tilt),
            index: self._dir(side, tilt),
        }
        self._support_c0 = self._p0 + (a + toward * gap) * self._axis
        self._support_n0 = self._dir(side, below)
        # rolling tangent: across the pinch line and the tool axis
        pinch_line = self._n0[index] - self._n0[self._thumb]
        t = np.cross(self._axis, pinch_line)
        self._tangent0 = t / norm3(t) * (1.0 if t[2] >= 0 else -1.0)
        self._side = side
        r = self._radius_at(a)
        self._reach = {i: r + self._tip_radius[i] for i in (self._thumb, index)}
        self._reach_support = self._radius_at(a + toward * gap) + self._tip_radius[support]
        self._support_axial = a + toward * gap
        self._roll_max = self._feasible_stroke()

    def _feasible_stroke(self) -> float:
        """(m) the largest roll stroke (of HELD_ROLL_STROKE_M, 3/4, 1/2, 1/4) that both pinching fingertips
        reach at their mean squeeze, both ways, within HELD_REACH_TOL_M of the error without a stroke."""
        depth = 0.5 * (HELD_SQUEEZE_RANGE_M[0] + HELD_SQUEEZE_RANGE_M[1])
        err0 = None
        for scale in (0.0, 1.0, 0.75, 0.5, 0.25):
            u = scale * HELD_ROLL_STROKE_M
            ok = True
            for sign in (1.0, -1.0):
                goals = {
                    i: self._centre0 + self._n0[i] * (self._reach[i] - depth) + s * sign * u * self._tangent0
                    for i, s in ((self._thumb, 1.0), (self._index, -1.0))
                }
                err = max(self._ik(goals, self._q_grasp)[1].values())
                if err0 is None:
                    err0 = err
                ok = ok and err <= err0 + HELD_REACH_TOL_M
            if ok and scale > 0.0:
                return u
        return 0.25 * HELD_ROLL_STROKE_M

    def _radius_at(self, z: float) -> float:
        """(m) the tool's largest radius about its axis within HELD_RADIUS_BAND_M of axial position z."""
        near = np.abs(self._vert_z - z) <= HELD_RADIUS_BAND_M
        if not near.any():
            near = np.abs(self._vert_z - z) <= np.abs(self._vert_z - z).min() + 1e-9
        return float(self._vert_r[near].max())

    # ------------------------------------------------------------------------------------------- trajectory
    def reset(self, rng: np.random.Generator) -> None:
        n_groups = max(1, math.ceil(self.duration_s / (N_WAYPOINTS * SEGMENT_S) - 1e-9))
        n = N_WAYPOINTS * n_groups
        z = np.array([0.0, 0.0, 1.0])
        pinch_line = self._n0[self._index] - self._n0[self._thumb]
        pinch_line = pinch_line / norm3(pinch_line)
        rot, roll = [], []
        for _ in range(n):
            spin, tilt = np.radians(rng.uniform(-1.0, 1.0, size=2) * [HELD_SPIN_MAX_DEG, HELD_TILT_MAX_DEG])
            rot.append(spin * z + tilt * pinch_line)
            roll.append(float(rng.uniform(-1.0, 1.0)) * self._roll_max)
        trans = rng.uniform(-1.0, 1.0, size=(n, 3)) * np.asarray(HELD_TRANSLATION_MAX_M)
        self._rot_wp = np.vstack([np.zeros(3), np.array(rot)])
        self._roll_wp = np.concatenate([[0.0], roll])
        self._trans_wp = np.vstack([np.zeros(3), trans])
        nf = len(self._slices)
        self._squeeze = rng.uniform(*HELD_SQUEEZE_RANGE_M, size=nf)
        self._squeeze[self._support] = rng.uniform(*HELD_SUPPORT_SQUEEZE_M)
        self._targets = self.scene.axes.q_start.copy()
        self._step_count = 0
        self._tips_on_tool: list[int] = []

    # ------------------------------------------------------------------------------------- tool contacts
    def fingertips_on_tool(self, model: mujoco.MjModel, data: mujoco.MjData) -> int:
        """Number of fingertips pressing on the tool itself: a contact between a tip link's collision geom and
        a tool collision geom with normal force > HELD_TOOL_CONTACT_N (unlike the touch sensors, which also
        read fingertip-on-fingertip contact and need CONTACT_THRESHOLD_N = 0.05 N, more than a pencil's
        weight)."""
        on = set()
        for k in range(data.ncon):
            g1, g2 = (int(g) for g in data.contact[k].geom)
            if g1 in self._tool_geoms:
                finger = self._tip_geom_finger.get(g2)
            elif g2 in self._tool_geoms:
                finger = self._tip_geom_finger.get(g1)
            else:
                continue
            if finger is None or finger in on:
                continue
            mujoco.mj_contactForce(model, data, k, self._force6)
            if self._force6[0] > HELD_TOOL_CONTACT_N:
                on.add(finger)
        return len(on)

    def on_frame(self, model: mujoco.MjModel, data: mujoco.MjData, k: int) -> bool:
        """Called by the episode loop after frame k is recorded: counts the fingertips on the tool
        (describe()["tool_fingertips"]); True (dropped) once no fingertip was on the tool for HELD_DROP_FRAMES
        frames in a row (catches a tool lying in the palm, which the generic drop check misses)."""
        self._tips_on_tool.append(self.fingertips_on_tool(model, data))
        recent = self._tips_on_tool[-HELD_DROP_FRAMES:]
        return len(recent) >= HELD_DROP_FRAMES and max(recent) == 0

    def describe(self) -> dict:
        n = np.asarray(self._tips_on_tool, dtype=np.int64)
        share = np.bincount(np.minimum(n, 2), minlength=3) / max(len(n), 1)
        return {
            "name": self.name,
            "tool_gravcomp": 0.0,
            "external_wrench_N": 0.0,
            "external_wrench_Nm": 0.0,
            "tool_fingertips": n.tolist(),
            "tool_fingertips_share": dict(zip(("0", "1", "2+"), share.round(6).tolist(), strict=True)),
            "drop_rule": f"no fingertip on the tool for {HELD_DROP_FRAMES} frames",
            "handover_s": HELD_SETTLE_S,
            "handover_guide_force_max_N": GUIDE_FORCE_MAX_N,
            "handover_guide_torque_max_Nm": GUIDE_TORQUE_MAX_NM,
            "handover_tool_gravcomp": self._gravcomp0,
            "fingers": {
                "thumb": self.scene.hand.fingers[self._thumb].name,
                "pinch": self.scene.hand.fingers[self._index].name,
                "support": self.scene.hand.fingers[self._support].name,
            },
            "pinch_axial_m": self._pinch_axial,
            "tool_com_axial_m": self._com_z,
            "handover_slide_m": self._shift,
            "pinch_tilt_deg": self._pinch_tilt_deg,
            "pinch_ik_error_m": self._pinch_err,
            "support_gap_m": self._support_gap,
            "support_deg": self._support_deg,
            "support_ik_error_m": self._support_err,
            "roll_stroke_max_m": self._roll_max,
            "waypoint_rotvec_world_rad": self._rot_wp.tolist(),
            "waypoint_roll_stroke_m": self._roll_wp.tolist(),
            "waypoint_translation_world_m": self._trans_wp.tolist(),
            "squeeze_m": self._squeeze.tolist(),
            "duration_s": self.duration_s,
        }

    def _plan(self, t: float) -> tuple[np.ndarray, np.ndarray, float]:
        """Tripod frame at time t: translation (3,), rotation (3, 3) about the pinch, roll stroke (m)."""
        k, tau = _segment(t, len(self._rot_wp) - 1)
        s, _ = _min_jerk(tau)
        r = self._rot_wp[k] + s * (self._rot_wp[k + 1] - self._rot_wp[k])
        p = self._trans_wp[k] + s * (self._trans_wp[k + 1] - self._trans_wp[k])
        u = self._roll_wp[k] + s * (self._roll_wp[k + 1] - self._roll_wp[k])
        return p, rotvec_to_matrix(r), float(u)

    # --------------------------------------------------------------------------------------------- control
    def step(self, model: mujoco.MjModel, data: mujoco.MjData, t: float) -> None:
        sc = self.scene
        if t < 0.0:  # hand-over: a guide holds the tool at its start while the fingers close, then lets go
            w = min(1.0, max(0.0, -t / HELD_RELEASE_S))
            model.body_gravcomp[sc.tool_body] = w * self._gravcomp0
            if w > 0.0:  # the guide slides the tool along its axis to the grasp's pose, then holds it there
                s_slide, _ = _min_jerk((t + self.settle_s) / HELD_SLIDE_S)
                apply_guide(model, data, sc, self._p_start + s_slide * (self._p0 - self._p_start), self._R0)
                data.xfrc_applied[sc.tool_body] *= w
            else:
                data.xfrc_applied[sc.tool_body] = 0.0
        elif self._step_count >= 0 and model.body_gravcomp[sc.tool_body] != 0.0:
            model.body_gravcomp[sc.tool_body] = 0.0
            data.xfrc_applied[sc.tool_body] = 0.0
        if self._step_count % FINGER_IK_EVERY == 0:
            self._finger_ik(model, data, t)
        self._step_count += 1
        data.ctrl[sc.actuator_ids] = self._targets

    def _finger_targets(self, t: float, data=None) -> dict:
        """Fingertip centre goals (world) at time t: the planned tripod about the tool's pinch point."""
        dp, Rg, u = self._plan(max(t, 0.0))
        c_des = self._centre0 + dp
        if data is None:
            c_act = c_des
        else:
            b = self.scene.tool_body
            c_act = data.xpos[b] + data.xmat[b].reshape(3, 3)[:, 2] * self._pinch_axial
        c = c_des + HELD_CARRY_GAIN * (c_des - c_act)
        approach = HELD_APPROACH_M * min(1.0, max(0.0, (-t - HELD_RELEASE_S) / HELD_APPROACH_S))
        tgt = {}
        tan = Rg @ self._tangent0
        for i, sign in ((self._thumb, 1.0), (self._index, -1.0)):
            depth = self._reach[i] - self._squeeze[i] + approach
            tgt[i] = c + Rg @ self._n0[i] * depth + sign * u * tan
        i = self._support
        depth = self._reach_support - self._squeeze[i] + approach
        tgt[i] = c + Rg @ (self._support_c0 - self._centre0 + self._support_n0 * depth)
        if data is not None and t >= 0.0:  # pitch feedback: push the tool's supported part toward the plan
            b = self.scene.tool_body
            a_s = self._support_axial
            s_act = data.xpos[b] + data.xmat[b].reshape(3, 3)[:, 2] * a_s
            s_des = c_des + Rg @ (self._R0[:, 2] * (a_s - self._pinch_axial))
            tgt[i] = tgt[i] + HELD_SUPPORT_GAIN * _clip_norm(s_des - s_act, HELD_SUPPORT_FEEDBACK_MAX_M)
        return tgt

    def _finger_ik(self, model, data, t: float) -> None:
        sc = self.scene
        q_all = data.qpos[sc.joint_qpos]
        goals = self._finger_targets(t, data)
        for i, sl in enumerate(self._slices):
            if i not in goals:
                self._targets[sl] = self._q_grasp[sl]
                continue
            body = int(sc.tip_bodies[i])
            c = data.xpos[body]
            e = _clip_norm(goals[i] - c, IK_MAX_STEP_M)
            mujoco.mj_jac(model, data, self._jacp, None, c, body)
            dofs = sc.joint_dof[sl]
            Jf = self._jacp[:, dofs]
            J_pinv = Jf.T @ _inv(Jf @ Jf.T + self._damping_eye)
            q = q_all[sl]
            dq = J_pinv @ e + NULL_PULL * (np.eye(len(dofs)) - J_pinv @ Jf) @ (self._q_grasp[sl] - q)
            self._targets[sl] = np.clip(q + dq, self._lower[sl], self._upper[sl])


MOTIONS["held"] = HeldMotion
