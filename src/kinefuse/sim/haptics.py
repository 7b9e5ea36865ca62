"""Haptic readout by sensor name: joint positions and velocities, fingertip contact, proximal 3-axis force.

Per-joint layout (HandSpec joint order, as the episode schema wants):
- joint_pos (J,) rad, joint_vel (J,) rad/s: `jointpos` / `jointvel` sensors;
- contact (J,) {0, 1}: a fingertip `touch` sensor (sum of normal contact forces inside a site enclosing the
  tip sphere) above CONTACT_THRESHOLD_N, put on the joint whose child link carries that tip
  (HandSpec.contact_mask); 0 on all other joints;
- force (J, 3) N: a 3-axis `force` sensor at a site on the child link of each F/T joint (HandSpec.ft_mask),
  expressed in that link's frame (MuJoCo's convention: the force the parent exerts on the child's subtree,
  including the subtree's weight and inertia); 0 where ft_available = 0. Noise is added by the caller. Also:
  the hand-tool contacts of MuJoCo (`data.contact`) give the deepest interpenetration and whether any finger
  touches the tool.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from kinefuse.sim import constants as C


@dataclass
class HapticSample:
    """One reading. joint_pos, joint_vel (J,) float64; touch_N (F,) float64 (0 for fingers without sensor);
    contact (J,) uint8; force_N (J, 3) float64 (clean); ft_available (J,) uint8."""

    joint_pos: np.ndarray
    joint_vel: np.ndarray
    touch_N: np.ndarray
    contact: np.ndarray
    force_N: np.ndarray
    ft_available: np.ndarray


class HapticReader:
    """Reads the hand's sensors of a compiled scene by name (sim/constants.py)."""

    def __init__(self, model: mujoco.MjModel, hand):
        self.hand = hand
        J = hand.n_joints

        def adr(name: str, dim: int) -> int:
            s = model.sensor(name)
            if int(s.dim[0]) != dim:
                raise ValueError(f"sensor {name!r} has dim {int(s.dim[0])}, expected {dim}")
            return int(s.adr[0])

        self._q_adr = np.array([adr(C.joint_pos_sensor(j), 1) for j in hand.joint_names], dtype=np.int64)
        self._qd_adr = np.array([adr(C.joint_vel_sensor(j), 1) for j in hand.joint_names], dtype=np.int64)
        self._touch = [(i, adr(C.touch_sensor(f.name), 1)) for i, f in enumerate(hand.fingers) if f.contact]
        # joint index that carries finger i's contact: the contact_mask joint of that finger
        self._contact_joint = {}
        for i, f in enumerate(hand.fingers):
            idx = [
                hand.joint_names.index(j) for j in f.joints if hand.contact_mask[hand.joint_names.index(j)]
            ]
            if f.contact and idx:
                self._contact_joint[i] = idx[-1]
        self._ft = [(k, adr(C.ft_sensor(j), 3)) for k, j in enumerate(hand.joint_names) if hand.ft_mask[k]]
        self.ft_available = hand.ft_mask.astype(np.uint8)
        self._J = J

    def read(self, data: mujoco.MjData) -> HapticSample:
        """Sensor values of the current state (after mj_forward or mj_step)."""
        sd = data.sensordata
        q = sd[self._q_adr].astype(np.float64)
        qd = sd[self._qd_adr].astype(np.float64)
        touch = np.zeros(self.hand.n_fingers)
        contact = np.zeros(self._J, np.uint8)
        for i, a in self._touch:
            touch[i] = sd[a]
            if i in self._contact_joint and sd[a] > C.CONTACT_THRESHOLD_N:
                contact[self._contact_joint[i]] = 1
        force = np.zeros((self._J, 3))
        for k, a in self._ft:
            force[k] = sd[a : a + 3]
        return HapticSample(q, qd, touch, contact, force, self.ft_available.copy())


def hand_tool_contacts(
    data: mujoco.MjData, hand_geom_mask: np.ndarray, tool_geom_mask: np.ndarray
) -> tuple[float, int]:
    """Deepest hand-tool interpenetration (m, >= 0) and the number of hand-tool contacts now.

    Args:
        data: MjData after a step/forward.
        hand_geom_mask, tool_geom_mask: (ngeom,) bool, which geoms belong to the hand / the tool.
    """
    n = data.ncon
    if n == 0:
        return 0.0, 0
    geom = data.contact.geom[:n]
    dist = data.contact.dist[:n]
    g1, g2 = geom[:, 0], geom[:, 1]
    pair = (hand_geom_mask[g1] & tool_geom_mask[g2]) | (tool_geom_mask[g1] & hand_geom_mask[g2])
    if not pair.any():
        return 0.0, 0
    return float(max(0.0, -float(dist[pair].min()))), int(pair.sum())
