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
        if not (np.isfinite(duration_s) and duration_s > 0):
            raise InputError(f"duration_s: must be > 0, got {duration_s!r}")
        self.scene = scene
        self.duration_s = float(duration_s)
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
        if t <= 0.0:
            k, tau = 0, 0.0
        elif t >= n * seg:
            k, tau = n - 1, 1.0
        else:
            k = min(int(t // seg), n - 1)
            tau = (t - k * seg) / seg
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
