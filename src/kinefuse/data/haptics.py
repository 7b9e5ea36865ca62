"""The per-frame haptic tensor h_t of an episode (paper, section III; layout: `kinefuse.haptic_layout`).

h_t has shape (J, tau, 7): J joints in finger-major order (proximal -> distal), tau past steps at the camera
rate ending at frame t, oldest first (h[:, -1] is frame t itself), and the channels of
`kinefuse.haptic_layout.CHANNELS`. Before the episode has tau frames of history (t < tau - 1) the missing past
steps repeat frame 0, as a tracker started at frame 0 would see: history index k holds frame
max(t - tau + 1 + k, 0).

Masks: contact is zero on joints without a contact sensor (`contact_mask`, when given, enforces it); force is
zero wherever ft_available is 0, and ft_available is carried as the last channel so the encoder can tell "no
force" from "no sensor".
"""

from __future__ import annotations

import numpy as np

from kinefuse import schema as S
from kinefuse.errors import InputError
from kinefuse.haptic_layout import TAU, stack_channels


def _check(joint_pos, joint_vel, contact, force, ft_available, contact_mask) -> tuple[int, int]:
    q = np.asarray(joint_pos)
    if q.ndim != 2 or q.shape[0] < 1 or q.shape[1] < 1:
        raise InputError(f"joint_pos: expected shape (T, J) with T, J >= 1, got {q.shape}")
    T, J = q.shape
    for name, a, shape in (
        ("joint_vel", joint_vel, (T, J)),
        ("contact", contact, (T, J)),
        ("force", force, (T, J, 3)),
        ("ft_available", ft_available, (T, J)),
    ):
        if np.shape(a) != shape:
            raise InputError(f"{name}: expected shape {shape} (like joint_pos), got {np.shape(a)}")
    if contact_mask is not None and np.shape(contact_mask) != (J,):
        raise InputError(f"contact_mask: expected shape ({J},), got {np.shape(contact_mask)}")
    return T, J


def _history(T: int, t: np.ndarray, tau: int) -> np.ndarray:
    """(len(t), tau) frame indices max(t - tau + 1 + k, 0), oldest first."""
    if not isinstance(tau, int | np.integer) or tau < 1:
        raise InputError(f"tau: must be an integer >= 1, got {tau!r}")
    if t.size and (t.min() < 0 or t.max() >= T):
        raise InputError(f"t: frame {int(t.min() if t.min() < 0 else t.max())} out of range [0, {T})")
    return np.maximum(t[:, None] - (tau - 1) + np.arange(tau)[None, :], 0)


def _assemble(joint_pos, joint_vel, contact, force, ft_available, idx, contact_mask) -> np.ndarray:
    """Gather frames idx (N, tau) into (N, J, tau, 7) float32."""
    c = np.asarray(contact)[idx].astype(np.float32)
    if contact_mask is not None:
        c = c * np.asarray(contact_mask, dtype=np.float32)
    h = stack_channels(
        np.asarray(joint_pos)[idx],
        np.asarray(joint_vel)[idx],
        c,
        np.asarray(force)[idx],
        np.asarray(ft_available)[idx],
    )  # N, tau, J, 7
    return np.ascontiguousarray(np.swapaxes(h, 1, 2))


def haptic_tensor(
    joint_pos: np.ndarray,
    joint_vel: np.ndarray,
    contact: np.ndarray,
    force: np.ndarray,
    ft_available: np.ndarray,
    t: int,
    tau: int = TAU,
    contact_mask: np.ndarray | None = None,
) -> np.ndarray:
    """The haptic tensor of frame t.

    Args:
        joint_pos: (T, J) rad. joint_vel: (T, J) rad/s. contact: (T, J) 0/1. force: (T, J, 3) N.
        ft_available: (T, J) 0/1.
        t: frame index in [0, T).
        tau: history length (camera-rate steps, including frame t).
        contact_mask: optional (J,) bool, True on joints with a contact sensor; contact is zeroed elsewhere.

    Returns:
        (J, tau, 7) float32 with channels [q, qdot, contact, fx, fy, fz, ft_available]; [:, k] is frame
        max(t - tau + 1 + k, 0).
    """
    T, _ = _check(joint_pos, joint_vel, contact, force, ft_available, contact_mask)
    if not isinstance(t, int | np.integer):
        raise InputError(f"t: frame index must be an integer, got {t!r}")
    idx = _history(T, np.array([int(t)]), tau)
    return _assemble(joint_pos, joint_vel, contact, force, ft_available, idx, contact_mask)[0]


def haptic_tensors(arrays: dict[str, np.ndarray], tau: int = TAU, contact_mask: np.ndarray | None = None):
    """The haptic tensors of every frame of an episode.

    Args:
        arrays: an episode's arrays (at least joint_pos, joint_vel, contact, force, ft_available; see schema).
        tau, contact_mask: as `haptic_tensor`.

    Returns:
        (T, J, tau, 7) float32; entry t equals `haptic_tensor(..., t, tau)`.
    """
    for key in (S.JOINT_POS, S.JOINT_VEL, S.CONTACT, S.FORCE, S.FT_AVAILABLE):
        if key not in arrays:
            raise InputError(f"arrays: {key!r} is missing")
    a = [arrays[k] for k in (S.JOINT_POS, S.JOINT_VEL, S.CONTACT, S.FORCE, S.FT_AVAILABLE)]
    T, _ = _check(*a, contact_mask)
    idx = _history(T, np.arange(T), tau)
    return _assemble(*a, idx, contact_mask)
