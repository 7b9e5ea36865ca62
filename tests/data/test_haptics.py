"""Haptic tensor of an episode (kinefuse.haptic_layout): channels, history order, start padding, masks."""

from __future__ import annotations

import numpy as np
import pytest

from kinefuse import haptic_layout as L
from kinefuse import schema as S
from kinefuse.data import haptics as H
from kinefuse.errors import InputError


def _hand_made(T=6, J=3):
    # value encodes (frame, joint) so every entry is traceable: q = 10 t + j, qdot = -(10 t + j)
    t = np.arange(T)[:, None]
    j = np.arange(J)[None, :]
    q = (10.0 * t + j).astype(np.float64)
    contact = np.zeros((T, J), np.uint8)
    contact[:, 2] = t[:, 0] % 2  # only joint 2 has a contact sensor
    contact[3, 0] = 1  # a spurious reading on a joint without a sensor (masked by contact_mask)
    ft = np.zeros((T, J), np.uint8)
    ft[:, 1] = 1  # only joint 1 carries F/T
    force = np.zeros((T, J, 3))
    force[:, 1] = np.stack([t[:, 0] + 0.1, t[:, 0] + 0.2, t[:, 0] + 0.3], -1)
    return {
        S.JOINT_POS: q,
        S.JOINT_VEL: -q,
        S.CONTACT: contact,
        S.FORCE: force,
        S.FT_AVAILABLE: ft,
    }


def test_channels_and_history_order():
    a = _hand_made()
    h = H.haptic_tensor(a[S.JOINT_POS], a[S.JOINT_VEL], a[S.CONTACT], a[S.FORCE], a[S.FT_AVAILABLE], t=5)
    assert h.shape == (3, 4, 7) and h.dtype == np.float32
    assert L.CHANNELS == ("q", "qdot", "contact", "fx", "fy", "fz", "ft_available")
    # history oldest first, ending at t = 5: frames 2, 3, 4, 5
    np.testing.assert_array_equal(h[0, :, L.CH_Q], [20, 30, 40, 50])
    np.testing.assert_array_equal(h[2, :, L.CH_Q], [22, 32, 42, 52])
    np.testing.assert_array_equal(h[1, :, L.CH_QDOT], [-21, -31, -41, -51])
    np.testing.assert_array_equal(h[2, :, L.CH_CONTACT], [0, 1, 0, 1])
    np.testing.assert_allclose(h[1, :, L.CH_FX], [2.1, 3.1, 4.1, 5.1], rtol=1e-6)
    np.testing.assert_allclose(h[1, -1, L.CH_FX : L.CH_FZ + 1], [5.1, 5.2, 5.3], rtol=1e-6)
    np.testing.assert_array_equal(h[:, :, L.CH_FT_AVAILABLE], [[0] * 4, [1] * 4, [0] * 4])
    # no force on joints without F/T
    assert not h[[0, 2], :, L.CH_FX : L.CH_FZ + 1].any()


def test_padding_repeats_frame_zero():
    a = _hand_made()
    args = [a[k] for k in (S.JOINT_POS, S.JOINT_VEL, S.CONTACT, S.FORCE, S.FT_AVAILABLE)]
    np.testing.assert_array_equal(H.haptic_tensor(*args, t=0)[1, :, L.CH_Q], [1, 1, 1, 1])
    np.testing.assert_array_equal(H.haptic_tensor(*args, t=2)[1, :, L.CH_Q], [1, 1, 11, 21])
    np.testing.assert_array_equal(H.haptic_tensor(*args, t=2, tau=1)[1, :, L.CH_Q], [21])
    np.testing.assert_array_equal(H.haptic_tensor(*args, t=1, tau=6)[0, :, L.CH_Q], [0, 0, 0, 0, 0, 10])


def test_masks():
    a = _hand_made()
    args = [a[k] for k in (S.JOINT_POS, S.JOINT_VEL, S.CONTACT, S.FORCE, S.FT_AVAILABLE)]
    assert H.haptic_tensor(*args, t=3)[0, -1, L.CH_CONTACT] == 1  # raw reading passed through
    masked = H.haptic_tensor(*args, t=3, contact_mask=np.array([False, False, True]))
    assert masked[0, -1, L.CH_CONTACT] == 0
    # force recorded on a joint whose ft_available is 0 is zeroed
    args[3] = args[3].copy()
    args[3][:, 0] = 9.0
    h = H.haptic_tensor(*args, t=3)
    assert not h[0, :, L.CH_FX : L.CH_FZ + 1].any()


def test_batched_matches_single():
    rng = np.random.default_rng(0)
    T, J = 9, 16
    a = {
        S.JOINT_POS: rng.normal(size=(T, J)),
        S.JOINT_VEL: rng.normal(size=(T, J)),
        S.CONTACT: rng.integers(0, 2, (T, J)).astype(np.uint8),
        S.FORCE: rng.normal(size=(T, J, 3)),
        S.FT_AVAILABLE: rng.integers(0, 2, (T, J)).astype(np.uint8),
    }
    hs = H.haptic_tensors(a)
    assert hs.shape == (T, J, 4, 7)
    args = [a[k] for k in (S.JOINT_POS, S.JOINT_VEL, S.CONTACT, S.FORCE, S.FT_AVAILABLE)]
    for t in range(T):
        np.testing.assert_array_equal(hs[t], H.haptic_tensor(*args, t=t))


def test_bad_input():
    a = _hand_made()
    args = [a[k] for k in (S.JOINT_POS, S.JOINT_VEL, S.CONTACT, S.FORCE, S.FT_AVAILABLE)]
    with pytest.raises(InputError, match="t: frame 6 out of range"):
        H.haptic_tensor(*args, t=6)
    with pytest.raises(InputError, match="tau"):
        H.haptic_tensor(*args, t=1, tau=0)
    with pytest.raises(InputError, match="force: expected shape"):
        H.haptic_tensor(*args[:3], args[3][:, :2], args[4], t=1)
    with pytest.raises(InputError, match="'contact' is missing"):
        H.haptic_tensors({k: v for k, v in a.items() if k != S.CONTACT})
