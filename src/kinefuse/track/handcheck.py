"""The estimate against the hand: where the fingertips say the tool is.

The tool is held, so the hand is a second witness beside the image. Through the hand-eye transform T_cam_palm
the hand's kinematics put the fingertips in the camera frame (`fingertips_cam`); one frame's hand is a
`HandFrame` (the fingertips' centroid and principal direction, and the fingertips whose contact sensor
fires). `HandCheck` reads an estimate against it:

- `hand_cm`: the estimate's centre's distance from the fingertips' centroid (it left the hand when far);
- `contact_cm`: the gap between the estimate's surface and the nearest contacting fingertip's sphere
  (`contact_gap_cm`; None without contact);
- `flip_deg`: the angle of the estimate's long axis from the grasp prior (the calibration's `palm_axis`
  through T_cam_palm; None without it or without the calibration's flip rule): an estimate turned end for
  end against the grasp;
- and, for the divergence model's hand features, the angle between the long axis and the fingertips'
  principal direction (`hand_geometry`).

What these numbers mean for the status is `kinefuse.track.status.StatusJudge`'s; the registration takes its
prior from the same fingertips (`fingertip_prior`, `kinefuse.track.register`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


def fingertips_cam(hand, joint_pos: np.ndarray, T_cam_palm: np.ndarray) -> np.ndarray:
    """Every fingertip's centre (K,3) in the camera frame (the hand's kinematics through T_cam_palm)."""
    tips = hand.tip_positions(np.asarray(joint_pos, np.float64), fast=True)
    return tips @ T_cam_palm[:3, :3].T + T_cam_palm[:3, 3]


def centroid_axis(tips: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centroid (3,), unit principal direction (3,)) of fingertips (K,3)."""
    c = tips.mean(0)
    _, _, vt = np.linalg.svd(tips - c)
    return c, vt[0] / np.linalg.norm(vt[0])


def fingertip_prior(hand, joint_pos: np.ndarray, T_cam_palm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centre (3,), unit axis (3,)) in the camera frame: the fingertips' centroid and principal direction."""
    return centroid_axis(fingertips_cam(hand, joint_pos, T_cam_palm))


@dataclass
class HandFrame:
    """The hand in one frame, in the camera frame: the fingertips' centroid and principal direction (the
    registration's prior, `fingertip_prior`) and the contacting fingertips (`contact_tips`; None: none)."""

    centre: np.ndarray
    axis: np.ndarray
    touching: tuple[np.ndarray, np.ndarray] | None


def hand_frame(hand, joint_pos, contact, T_cam_palm: np.ndarray, tips=None) -> HandFrame:
    """`HandFrame` of one haptic record (joint positions and contact flags) through the hand-eye transform
    (the hand's kinematics once; `tips`: its `fingertips_cam`, where already computed)."""
    tips = fingertips_cam(hand, joint_pos, T_cam_palm) if tips is None else tips
    centre, axis = centroid_axis(tips)
    return HandFrame(centre, axis, contact_tips(hand, joint_pos, contact, T_cam_palm, tips))


def hand_geometry(frame: HandFrame, surface, tool_axis, P: np.ndarray):
    """(hand_cm (N,), contact_cm (N,) or None without contact, tip_axis_deg (N,)) of N estimates P (N,4,4):
    the centre's distance from the fingertips' centroid, the surface's gap to the contacting fingertips
    (`contact_gap_cm`; `surface`: the tool's model points' cKDTree) and the angle between the tool's long axis
    and the fingertips' principal direction (0-90 deg)."""
    P = np.asarray(P, np.float64)
    hand_cm = np.linalg.norm(P[:, :3, 3] - frame.centre, axis=1) * 100.0
    contact = None
    if frame.touching is not None:
        contact = np.array([contact_gap_cm(surface, frame.touching, T) for T in P])
    axes = P[:, :3, :3] @ np.asarray(tool_axis, np.float64)
    cos = np.abs(axes @ frame.axis) / np.linalg.norm(axes, axis=1)
    return hand_cm, contact, np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))


def hand_distance_cm(hand, joint_pos: np.ndarray, T_cam_palm: np.ndarray, T_cam_obj: np.ndarray) -> float:
    """Distance (cm) of an estimate's centre from the fingertips' centroid in the camera frame (the centre
    prior of the registration, `fingertip_prior`)."""
    centre, _ = fingertip_prior(hand, joint_pos, T_cam_palm)
    return centre_distance_cm(centre, T_cam_obj)


def centre_distance_cm(centre: np.ndarray, T_cam_obj: np.ndarray) -> float:
    """Distance (cm) of an estimate's centre from a fingertip centroid (both in the camera frame)."""
    return float(np.linalg.norm(np.asarray(T_cam_obj)[:3, 3] - centre) * 100.0)


def contact_tips(hand, joint_pos: np.ndarray, contact: np.ndarray, T_cam_palm: np.ndarray, tips=None):
    """(centres (K,3) in the camera frame, sphere radii (K,) m) of the fingertips whose contact sensor fires
    (`contact`: the record's (J,) flags on `hand.contact_mask`'s joints); None when none does. `tips`: every
    fingertip in the camera frame (`fingertips_cam`), where already computed."""
    flags = np.asarray(contact, np.float64) > 0.5
    on = [
        i
        for i, f in enumerate(hand.fingers)
        if f.contact
        and any(
            flags[hand.joint_names.index(j)] and hand.contact_mask[hand.joint_names.index(j)]
            for j in f.joints
        )
    ]
    if not on:
        return None
    tips = fingertips_cam(hand, joint_pos, T_cam_palm) if tips is None else tips
    radii = np.array([hand.fingers[i].tip_radius for i in on], np.float64)
    return tips[on], radii


def contact_gap_cm(surface, tips, T_cam_obj: np.ndarray) -> float:
    """Smallest gap (cm) between an estimate's surface and the contacting fingertips' spheres (`tips`:
    `contact_tips`' pair); `surface`: a scipy cKDTree of the tool's model points in the object frame (1000
    surface samples: ~2 mm apart on the pencil, finer than the centimetre bounds this is compared with)."""
    centres, radii = tips
    T = np.asarray(T_cam_obj, np.float64)
    d, _ = surface.query((centres - T[:3, 3]) @ T[:3, :3])  # object frame: R^T (x - t)
    return float(np.min(d - radii) * 100.0)


class HandChecks(NamedTuple):
    """One estimate against the hand (None: not known): the centre's distance from the fingertips' centroid
    (cm), the surface's gap to the contacting fingertips (cm), the long axis's angle from the grasp prior
    (deg). What the status's hand rules read (`kinefuse.track.status.StatusJudge`)."""

    hand_cm: float | None = None
    contact_cm: float | None = None
    flip_deg: float | None = None


class HandCheck:
    """The estimates of one tracker against its hand (module docstring).

    Args:
        hand: the `kinefuse.hand.HandSpec` whose joints the haptic records list.
        tool: the tracked `kinefuse.objects.Tool` (its long axis and model points).
        calibration: the `kinefuse.track.confidence.Calibration` whose grasp prior (`palm_axis`) and flip
            rule (`flip_min_deg`) apply.
    """

    def __init__(self, hand, tool, calibration) -> None:
        self.hand, self.tool, self.calibration = hand, tool, calibration
        self._surface = None  # KD-tree of the tool's model points, built at the first contact check

    def fingertips(self, joint_pos: np.ndarray, T_cam_palm: np.ndarray) -> np.ndarray:
        """`fingertips_cam` of this hand."""
        return fingertips_cam(self.hand, joint_pos, T_cam_palm)

    def frame(self, haptics, T_cam_palm: np.ndarray, tips: np.ndarray) -> HandFrame:
        """The `HandFrame` of a haptic record (`tips`: its fingertips in the camera frame)."""
        return hand_frame(self.hand, haptics.joint_pos, haptics.contact, T_cam_palm, tips)

    def contact_tips(self, haptics, T_cam_palm: np.ndarray, tips: np.ndarray):
        """`contact_tips` of a haptic record (`tips`: its fingertips in the camera frame)."""
        return contact_tips(self.hand, haptics.joint_pos, haptics.contact, T_cam_palm, tips)

    def grasp_axis(self, T_cam_palm: np.ndarray | None) -> np.ndarray | None:
        """The grasp prior (the calibration's `palm_axis`) in the camera frame; None without it or
        T_cam_palm."""
        if self.calibration.palm_axis is None or T_cam_palm is None:
            return None
        return T_cam_palm[:3, :3] @ np.asarray(self.calibration.palm_axis, np.float64)

    def geometry(self, frame: HandFrame | None, P: np.ndarray):
        """`hand_geometry` of the poses P (N,4,4) in the hand `frame` (None: no hand, then None)."""
        if frame is None:
            return None
        if self._surface is None:
            from scipy.spatial import cKDTree

            self._surface = cKDTree(np.asarray(self.tool.model_points, np.float64))
        return hand_geometry(frame, self._surface, self.tool.axis, P)

    def check(self, frame: HandFrame | None, P: np.ndarray, T_cam_palm: np.ndarray | None, g=None):
        """(`HandChecks`, `geometry`) of one pose P (1,4,4) in the hand `frame` (None: the hand is not known
        this frame); `g`: its `geometry`, where already computed. The flip angle needs only T_cam_palm (the
        grasp prior is in the palm frame), not the frame's haptics, and only where the calibration has the
        flip rule."""
        flip, prior = None, self.grasp_axis(T_cam_palm)
        if self.calibration.flip_min_deg is not None and prior is not None:
            from kinefuse.geometry.rot3 import angle_between_deg

            flip = angle_between_deg(np.asarray(P, np.float64)[0, :3, :3] @ np.asarray(self.tool.axis), prior)
        g = self.geometry(frame, P) if g is None else g
        if g is None:
            return HandChecks(None, None, flip), None
        return HandChecks(float(g[0][0]), None if g[1] is None else float(g[1][0]), flip), g
