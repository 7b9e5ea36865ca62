"""Visual encoder of the render-and-compare refiner (FoundationPose's refiner CNN, Wen et al. 2024).

A (rendered) and B (observed) 6-channel crops (RGB/255, normalised XYZ) go through the same stem (conv 7x7/2,
conv 3x3/2, two residual blocks); their features are concatenated along channels, then two residual blocks,
a conv 3x3/2 (stride 8 in all), two residual blocks and a 1x1 conv to D; the S/8 x S/8 map is flattened to
L = (S/8)^2 tokens of width D plus learnable positional embeddings.
"""

from __future__ import annotations

import torch
from torch import nn

from kinefuse.models.config import RefinerConfig

__all__ = ["VisualEncoder", "ConvBNReLU", "ResBlock"]

IN_CHANNELS = 6  # RGB/255 + XYZ


class ConvBNReLU(nn.Sequential):
    def __init__(self, c_in: int, c_out: int, kernel: int, stride: int = 1) -> None:
        super().__init__(
            nn.Conv2d(c_in, c_out, kernel, stride, padding=kernel // 2, bias=False),
            nn.BatchNorm2d(c_out),
            nn.ReLU(inplace=True),
        )


class ResBlock(nn.Module):
    """ResNet basic block (two 3x3 convs, identity skip)."""

    def __init__(self, c: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(c, c, 3, padding=1, bias=False),
            nn.BatchNorm2d(c),
            nn.ReLU(inplace=True),
            nn.Conv2d(c, c, 3, padding=1, bias=False),
            nn.BatchNorm2d(c),
        )
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(x + self.body(x))


class VisualEncoder(nn.Module):
    """(A: B,6,S,S, B_obs: B,6,S,S) -> B,L,D visual tokens, L = (S/8)^2."""

    def __init__(self, cfg: RefinerConfig) -> None:
        super().__init__()
        w1, w2, w3 = cfg.widths
        self.crop_px, self.n_tokens = cfg.crop_px, cfg.n_visual_tokens
        self.encode_single = nn.Sequential(
            ConvBNReLU(IN_CHANNELS, w1, 7, 2), ConvBNReLU(w1, w2, 3, 2), ResBlock(w2), ResBlock(w2)
        )
        self.encode_pair = nn.Sequential(
            ResBlock(2 * w2), ResBlock(2 * w2), ConvBNReLU(2 * w2, w3, 3, 2), ResBlock(w3), ResBlock(w3)
        )
        self.proj = nn.Conv2d(w3, cfg.dim, 1)
        self.pos_embed = nn.Parameter(torch.randn(1, self.n_tokens, cfg.dim) * 0.02)

    def _check(self, x: torch.Tensor, name: str) -> None:
        S = self.crop_px
        if x.dim() != 4 or tuple(x.shape[1:]) != (IN_CHANNELS, S, S):
            raise ValueError(f"{name}: expected B,{IN_CHANNELS},{S},{S} crops, got {tuple(x.shape)}")

    def forward(self, A: torch.Tensor, B_obs: torch.Tensor) -> torch.Tensor:
        self._check(A, "A (rendered crops)")
        self._check(B_obs, "B (observed crops)")
        if A.shape[0] != B_obs.shape[0]:
            raise ValueError(f"A and B: batch sizes differ ({A.shape[0]} vs {B_obs.shape[0]})")
        n = A.shape[0]
        # channels_last activations: faster convolutions on CPU (weights stay contiguous for safetensors)
        x = torch.cat((A, B_obs), dim=0).contiguous(memory_format=torch.channels_last)
        f = self.encode_single(x)
        f = self.encode_pair(torch.cat((f[:n], f[n:]), dim=1).contiguous(memory_format=torch.channels_last))
        tokens = self.proj(f).flatten(2).transpose(1, 2)  # B,L,D
        return tokens + self.pos_embed.to(tokens.dtype)
