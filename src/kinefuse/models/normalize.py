"""Haptic normalisation (statistics from the training set, stored with the model) and modality masks.

Haptic tensor h: ...xJxTAUxC, C = 7 channels [q, qdot, contact, fx, fy, fz, ft_available]
(`kinefuse.haptic_layout`).
Binary channels (contact, ft_available) are left unscaled. Masks zero channels for the modality ablations.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import torch
from torch import nn

from kinefuse.errors import InputError
from kinefuse.haptic_layout import BINARY_CHANNELS, MODALITIES, N_TOUCH
from kinefuse.haptic_layout import CHANNELS as HAPTIC_CHANNELS

__all__ = ["MODALITIES", "BINARY_CHANNELS", "HapticNormalizer", "mask_haptics", "modality_channels"]

MIN_STD = 1e-6  # below this a channel is taken as constant and only centred


def modality_channels(modalities: str | Iterable[str]) -> tuple[int, ...]:
    """Channel indices of `modalities` (a name or names from `MODALITIES`), sorted, without repeats."""
    mods = (modalities,) if isinstance(modalities, str) else tuple(modalities)
    out: set[int] = set()
    for m in mods:
        if m not in MODALITIES:
            raise InputError(f"modalities: unknown {m!r} (choose from {', '.join(MODALITIES)})")
        out.update(MODALITIES[m])
    return tuple(sorted(out))


def mask_haptics(h, modalities: str | Iterable[str]):
    """Zero the channels of `modalities` ("proprio", "ft", "contact", "touch", "all") in a copy of h
    (...xJxTAUxC, C the raw channels, or those and the touch ones). Numpy in -> numpy out; torch in -> torch
    out (differentiable, same dtype/device).
    """
    n = h.shape[-1]
    if n not in (len(HAPTIC_CHANNELS), len(HAPTIC_CHANNELS) + N_TOUCH):
        raise ValueError(
            f"haptics: expected ...xJxTAUx{len(HAPTIC_CHANNELS)} (x{len(HAPTIC_CHANNELS) + N_TOUCH} with the "
            f"touch channels), got {tuple(h.shape)}"
        )
    ch = tuple(c for c in modality_channels(modalities) if c < n)
    if not ch:
        return h.copy() if isinstance(h, np.ndarray) else h.clone()
    if isinstance(h, np.ndarray):
        out = h.copy()
        out[..., list(ch)] = 0
        return out
    keep = torch.ones(h.shape[-1], dtype=h.dtype, device=h.device)
    keep[list(ch)] = 0
    return h * keep


class HapticNormalizer(nn.Module):
    """Per-channel (optionally per-joint) standardisation of haptic tensors, statistics as buffers.

    Buffers `mean`, `std` (J,C) and `n_samples` are saved with the model (safetensors). Until `fit` is called
    it is the identity. Binary channels keep mean 0, std 1; constant channels (std < 1e-6) are only centred.
    """

    def __init__(self, n_joints: int, n_channels: int = len(HAPTIC_CHANNELS), per_joint: bool = True) -> None:
        super().__init__()
        self.n_joints, self.n_channels, self.per_joint = n_joints, n_channels, per_joint
        self.register_buffer("mean", torch.zeros(n_joints, n_channels))
        self.register_buffer("std", torch.ones(n_joints, n_channels))
        self.register_buffer("n_samples", torch.zeros((), dtype=torch.float64))

    def _check(self, h: torch.Tensor, name: str = "haptics") -> None:
        if h.dim() < 3 or h.shape[-3] != self.n_joints or h.shape[-1] != self.n_channels:
            raise ValueError(
                f"{name}: expected ...x{self.n_joints}xTAUx{self.n_channels}, got {tuple(h.shape)}"
            )

    @torch.no_grad()
    def fit(self, data: torch.Tensor | np.ndarray | Iterable) -> HapticNormalizer:
        """Set the statistics from training haptics: one ...xJxTAUxC array/tensor or an iterable of them.

        Sums are accumulated in float64 over all samples and history steps.
        """
        batches = [data] if isinstance(data, torch.Tensor | np.ndarray) else data
        c = len(HAPTIC_CHANNELS)  # the touch channels (after these) are not fitted
        s = torch.zeros(self.n_joints, c, dtype=torch.float64)
        s2 = torch.zeros_like(s)
        n = 0
        for b in batches:
            b = torch.as_tensor(b, dtype=torch.float64)
            if b.dim() < 3 or b.shape[-1] != c or b.shape[-3] != self.n_joints:
                self._check(b, "normalizer.fit data")
            if not bool(torch.isfinite(b).all()):
                raise InputError("normalizer.fit data: contains NaN or inf")
            flat = b[..., :c].reshape(-1, self.n_joints, b.shape[-2], c)
            s += flat.sum(dim=(0, 2))
            s2 += flat.pow(2).sum(dim=(0, 2))
            n += flat.shape[0] * flat.shape[2]
        if n == 0:
            raise InputError("normalizer.fit data: no samples")
        if not self.per_joint:
            s, s2 = s.sum(0, keepdim=True).expand_as(s), s2.sum(0, keepdim=True).expand_as(s2)
            n *= self.n_joints
        mean = s / n
        std = (s2 / n - mean.pow(2)).clamp_min(0).sqrt()
        std = torch.where(std < MIN_STD, torch.ones_like(std), std)
        mean[:, list(BINARY_CHANNELS)] = 0.0
        std[:, list(BINARY_CHANNELS)] = 1.0
        self.mean.zero_()
        self.std.fill_(1.0)
        self.mean[:, :c].copy_(mean)
        self.std[:, :c].copy_(std)
        self.n_samples.fill_(n)
        return self

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        """h: ...xJxTAUxC raw -> normalised, same shape."""
        self._check(h)
        return (h - self.mean[:, None, :].to(h.dtype)) / self.std[:, None, :].to(h.dtype)
