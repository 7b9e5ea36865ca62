"""The haptic tensor's layout: the one definition of its channels, history length and modality groups.

Per frame t the models read h_t of shape (J, TAU, N_CHANNELS) (paper, section III; docs/architecture.md,
"Haptic tensor"): J joints in finger-major order (fingers as the HandSpec orders them, joints proximal ->
distal), TAU past steps at the camera rate ending at frame t (oldest first, h[:, -1] is frame t), and the
channels of `CHANNELS`. Contact is zero on joints without a contact sensor; force is zero wherever
ft_available is 0, and ft_available is carried as the last channel so an encoder can tell "no force" from "no
sensor". Per-joint feature size TAU * N_CHANNELS = 28.

Training builds h_t from an episode's arrays (`kinefuse.data.haptics`), the streaming tracker from one
`HapticRecord` per step (`kinefuse.track.inputs.HapticHistory`); both put the channels together with
`stack_channels`, and the normaliser, the modality ablations and the force augmentation index them through the
constants here.

Touch channels (`TOUCH_CHANNELS`, a model with `RefinerConfig.touch`): appended after the raw channels, they
tie the hand to the hypothesis being refined, so they are computed per hypothesis (`kinefuse.data.touch`), not
per frame. On the joint that carries a finger's contact sensor, for each history step: a 1 ("site"), the
fingertip centre minus the hypothesis' centre, in camera axes, divided by the tool radius (px, py, pz: as the
XYZ crops), its signed distance to the tool surface at the hypothesis in cm (sd, positive outside) and the
outward surface normal there (nx, ny, nz, camera axes); zeros on every other joint, and everywhere when
the tracker does not know where the hand is (no T_cam_palm). They come normalised by construction: the
normaliser leaves them as they are.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "BINARY_CHANNELS",
    "CHANNELS",
    "CH_CONTACT",
    "CH_FORCE",
    "CH_FT_AVAILABLE",
    "CH_FX",
    "CH_FY",
    "CH_FZ",
    "CH_Q",
    "CH_QDOT",
    "MODALITIES",
    "N_CHANNELS",
    "N_TOUCH",
    "TAU",
    "TOUCH_CHANNELS",
    "stack_channels",
]

#: Per-joint channels, in order.
CHANNELS = ("q", "qdot", "contact", "fx", "fy", "fz", "ft_available")
N_CHANNELS = len(CHANNELS)
CH_Q, CH_QDOT, CH_CONTACT, CH_FX, CH_FY, CH_FZ, CH_FT_AVAILABLE = range(N_CHANNELS)
CH_FORCE = slice(CH_FX, CH_FZ + 1)  # the 3-axis force, N
TAU = 4  # past steps per haptic sample, at the camera rate

#: Touch channels, after the raw ones in a model with `RefinerConfig.touch` (module docstring).
TOUCH_CHANNELS = ("site", "px", "py", "pz", "sd", "nx", "ny", "nz")
N_TOUCH = len(TOUCH_CHANNELS)

#: Modality name -> the channel indices it covers (the haptic ablations zero them; indices past a tensor's
#: channels, the touch ones of a raw tensor, are skipped).
MODALITIES: dict[str, tuple[int, ...]] = {
    "proprio": (CH_Q, CH_QDOT),
    "contact": (CH_CONTACT,),
    "ft": (CH_FX, CH_FY, CH_FZ, CH_FT_AVAILABLE),
    "touch": tuple(range(N_CHANNELS, N_CHANNELS + N_TOUCH)),
    "all": tuple(range(N_CHANNELS + N_TOUCH)),
}
#: 0/1 channels: the normaliser leaves them unscaled.
BINARY_CHANNELS = (CH_CONTACT, CH_FT_AVAILABLE)


def stack_channels(joint_pos, joint_vel, contact, force, ft_available) -> np.ndarray:
    """The per-joint channels of any number of steps: (..., J, N_CHANNELS) float32.

    Args:
        joint_pos, joint_vel, contact, ft_available: (..., J) rad, rad/s, 0/1, 0/1.
        force: (..., J, 3) N; it is zeroed where ft_available is 0.
    """
    ft = np.asarray(ft_available).astype(np.float32)
    f = np.asarray(force).astype(np.float32) * ft[..., None]
    return np.concatenate(
        [
            np.asarray(joint_pos).astype(np.float32)[..., None],
            np.asarray(joint_vel).astype(np.float32)[..., None],
            np.asarray(contact).astype(np.float32)[..., None],
            f,
            ft[..., None],
        ],
        axis=-1,
    )
