"""The touch channels: what ties the hand to a pose hypothesis (layout: `kinefuse.haptic_layout`,
`TOUCH_CHANNELS`).

The raw haptic tensor lives in the hand's own frame, and the crops are relative to the hypothesis, so nothing
tells a refiner where the hypothesis sits against the fingers. The touch channels do: for every finger with a
contact sensor, on that sensor's joint and for each history step, the fingertip centre (the hand's kinematics
through T_cam_palm) about the hypothesis' centre, its signed distance to the tool's surface at the hypothesis
and the surface normal there, positions and normals in camera axes (the frame of the XYZ crops and of the
egocentric update). A contacting fingertip whose centre lies a fingertip radius outside the surface agrees
with the hypothesis; one 5 mm inside or outside says by how much, and in which direction, it is off.

Training pairs (`kinefuse.train.pairs`) and the tracker's refinement (`kinefuse.models.Refiner.refine`) build
them with the same `Touch`, one per frame, queried per hypothesis.
"""

from __future__ import annotations

import numpy as np

from kinefuse.errors import InputError
from kinefuse.haptic_layout import CH_Q, N_TOUCH

SD_SCALE_M = 0.01  # (m) the signed distance channel is in this unit (the translation update's bound)


def site_joints(hand) -> np.ndarray:
    """(F',) the joint of each finger's contact sensor (the touch channels' sites), fingers in order; fingers
    without one have no site."""
    mask = np.asarray(hand.contact_mask, dtype=bool)
    jf = np.asarray(hand.joint_finger)
    return np.array(
        [int(np.flatnonzero(mask & (jf == f))[0]) for f in range(hand.n_fingers) if (mask & (jf == f)).any()],
        dtype=np.int64,
    )


class Touch:
    """The sites of one frame, ready to be measured against any hypothesis.

    Args:
        hand: the HandSpec of the haptic tensor.
        window: (J, tau, C >= 7) raw haptic window of the frame (joint angles in channel CH_Q).
        T_cam_palm: (4, 4) the palm in the camera frame.
        surface: the tool's `kinefuse.objects.surface.ToolSurface`; radius: the tool's radius (m).
    """

    def __init__(self, hand, window, T_cam_palm, surface, radius: float) -> None:
        w = np.asarray(window, dtype=np.float64)
        if w.ndim != 3 or w.shape[0] != hand.n_joints:
            raise InputError(f"touch: expected a ({hand.n_joints}, tau, C) haptic window, got {w.shape}")
        T = np.asarray(T_cam_palm, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise InputError(f"T_cam_palm: expected a finite 4x4 pose, got shape {T.shape}")
        self.n_joints, self.tau = w.shape[0], w.shape[1]
        self.sites = site_joints(hand)
        fingers = np.asarray(hand.joint_finger)[self.sites]
        tips = np.asarray(hand.tip_positions(w[:, :, CH_Q].T, fast=True))[:, fingers]  # tau, S, 3 (palm)
        self.tips_cam = tips @ T[:3, :3].T + T[:3, 3]  # tau, S, 3
        self.surface, self.radius = surface, float(radius)

    def channels(self, T_hyp) -> np.ndarray:
        """(J, tau, N_TOUCH) float32 for one hypothesis (4, 4), or (B, J, tau, N_TOUCH) for (B, 4, 4)."""
        T = np.asarray(T_hyp, dtype=np.float64)
        single = T.ndim == 2
        T = T.reshape(-1, 4, 4)
        R, t = T[:, :3, :3], T[:, :3, 3]
        # p_obj = R^T (p_cam - t), for every hypothesis, step and site: B, tau, S, 3
        p = np.einsum("bji,tsj->btsi", R, self.tips_cam) - np.einsum("bji,bj->bi", R, t)[:, None, None, :]
        sd, normal = self.surface.query(p)
        # positions and normals in camera axes about the hypothesis' centre, the frame of the XYZ crops and of
        # the egocentric update: a contact's correction is then along its normal, whatever the hypothesis
        p_cam = self.tips_cam[None] - t[:, None, None, :]
        n_cam = np.einsum("bij,btsj->btsi", R, normal)
        out = np.zeros((len(T), self.n_joints, self.tau, N_TOUCH), dtype=np.float32)
        site = np.concatenate(
            [np.ones(sd.shape + (1,)), p_cam / self.radius, sd[..., None] / SD_SCALE_M, n_cam], axis=-1
        )  # B, tau, S, 8
        out[:, self.sites] = np.swapaxes(site, 1, 2)
        return out[0] if single else out


def touch_of(model_touch: bool, hand, window, T_cam_palm, surface, radius: float) -> Touch | None:
    """The `Touch` of a frame for a model that reads the touch channels, None for one that does not or where
    the hand's pose in the camera (T_cam_palm) or the window is unknown (the channels are then zeros)."""
    if not model_touch or T_cam_palm is None or window is None:
        return None
    return Touch(hand, window, T_cam_palm, surface, radius)


def touch_reader(uses_touch: bool, tool, hand):
    """frame -> its `Touch` (None for a model without touch channels or a frame without T_cam_palm), for
    evaluations over frame dicts ("haptics", "T_cam_palm" as FrameDataset gives them; `frame_tool`: the
    frame's own tool, default `tool`). A model with touch channels needs the hand its haptics belong to."""
    if not uses_touch:
        return lambda frame, frame_tool=None: None
    if hand is None:
        raise InputError("a model with touch channels needs the episodes' hand (hand=...)")

    def touch(frame: dict, frame_tool=None):
        t = tool if frame_tool is None else frame_tool  # arrays or CPU tensors: Touch reads them as float64
        return touch_of(True, hand, frame.get("haptics"), frame.get("T_cam_palm"), t.surface, t.radius)

    return touch
