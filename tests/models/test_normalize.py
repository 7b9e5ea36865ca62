"""Haptic normalisation statistics and modality masks."""

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from kinefuse.errors import InputError
from kinefuse.models import HapticNormalizer, mask_haptics


def _data(n=200, J=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    h = torch.randn(n, J, 4, 7, generator=g, dtype=torch.float64)
    h[..., 0] = h[..., 0] * 0.5 + 1.0  # q
    h[..., 3] = h[..., 3] * 4.0 - 2.0  # fx
    h[..., 2] = (h[..., 2] > 0).double()  # contact: binary
    h[..., 6] = 1.0  # ft_available
    h[:, 0, :, 3:6] = 0.0  # joint 0 has no F/T: constant zero
    h[:, 0, :, 6] = 0.0
    return h


def test_fit_standardises_per_joint_and_keeps_binary_channels():
    h = _data()
    norm = HapticNormalizer(5).fit(h)
    out = norm(h.float()).double()
    cont = [0, 1, 3, 4, 5]
    flat = out[:, 1:].reshape(-1, 4, 7)
    assert torch.allclose(flat.mean(dim=(0, 1))[cont], torch.zeros(5, dtype=torch.float64), atol=1e-3)
    assert torch.allclose(
        out[:, 1:, :, cont].std(dim=(0, 2)), torch.ones(4, 5, dtype=torch.float64), atol=1e-2
    )
    torch.testing.assert_close(out[..., [2, 6]], h[..., [2, 6]].float().double())
    assert torch.all(out[:, 0, :, 3:6] == 0) and torch.isfinite(out).all()
    assert norm.std[0, 3] == 1.0 and norm.n_samples == 200 * 4


def test_fit_from_batches_equals_fit_at_once():
    h = _data()
    a = HapticNormalizer(5).fit(h)
    b = HapticNormalizer(5).fit([h[:50], h[50:120].numpy(), h[120:]])
    torch.testing.assert_close(a.mean, b.mean)
    torch.testing.assert_close(a.std, b.std)
    c = HapticNormalizer(5, per_joint=False).fit(h)
    assert torch.all(c.mean == c.mean[0])


def test_statistics_are_buffers_in_the_checkpoint(tmp_path):
    norm = HapticNormalizer(5).fit(_data())
    save_file(norm.state_dict(), str(tmp_path / "n.safetensors"))
    back = HapticNormalizer(5)
    back.load_state_dict(load_file(str(tmp_path / "n.safetensors")))
    torch.testing.assert_close(back.mean, norm.mean)
    assert set(norm.state_dict()) == {"mean", "std", "n_samples"}


def test_bad_fit_data_raises():
    with pytest.raises(InputError, match="NaN"):
        HapticNormalizer(5).fit(torch.full((2, 5, 4, 7), float("nan")))
    with pytest.raises(ValueError, match="5x"):
        HapticNormalizer(5).fit(torch.zeros(2, 4, 4, 7))


@pytest.mark.parametrize(
    "mods, zeroed",
    [
        ("proprio", [0, 1]),
        ("ft", [3, 4, 5, 6]),
        ("contact", [2]),
        ("all", list(range(7))),
        (("contact", "ft"), [2, 3, 4, 5, 6]),
    ],
)
def test_mask_haptics(mods, zeroed):
    h = torch.rand(2, 5, 4, 7) + 0.5
    out = mask_haptics(h, mods)
    kept = [c for c in range(7) if c not in zeroed]
    assert torch.all(out[..., zeroed] == 0) and torch.equal(out[..., kept], h[..., kept])
    out_np = mask_haptics(h.numpy(), mods)
    assert isinstance(out_np, np.ndarray) and np.array_equal(out_np, out.numpy())
    assert torch.all(h > 0)  # input untouched
    with pytest.raises(InputError, match="modalities"):
        mask_haptics(h, "vision")
