"""Visual encoder of the render-and-compare refiner (FoundationPose's refiner CNN, Wen et al. 2024).

A (rendered) and B (observed) 6-channel crops (RGB/255, normalised XYZ) go through the same stem (conv 7x7/2,
conv 3x3/2, two residual blocks); their features are concatenated along channels, then two residual blocks,
a conv 3x3/2 (stride 8 in all), two residual blocks and a 1x1 conv to D; the S/8 x S/8 map is flattened to
L = (S/8)^2 tokens of width D plus learnable positional embeddings.

Object focus (`RefinerConfig.focus = "seg"`): the tool is a few pixels wide in a crop full of hand and
background, and a refiner fed the raw observed crop learns the context, not the tool (docs/training.md). A
small U-Net (`ToolSegmenter`, 62k parameters) reads A and B together (the render says where to look) and
predicts the tool's visible mask in B; B is multiplied by the predicted probability before the encoder. It
is vision only, so every encoder, V-only included, sees the same visual input; the simulator's mask is only
its training label (`kinefuse.train.losses.mask_loss`).
"""

from __future__ import annotations

import torch
from torch import nn

from kinefuse.models.config import RefinerConfig

__all__ = ["VisualEncoder", "ToolSegmenter", "ConvBNReLU", "ResBlock", "fuse_conv_bn"]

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


def fuse_conv_bn(module: nn.Module) -> nn.Module:
    """Fold every BatchNorm2d that directly follows a Conv2d in an nn.Sequential into the convolution (eval
    statistics; the BatchNorm becomes an Identity), in place: the same function of the input without the
    BatchNorm ops (~5 % of the cpu preset's network time at batch 1). Only for inference: the module must be
    in eval mode."""
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    if module.training:
        raise ValueError("fuse_conv_bn: the module must be in eval mode")
    for seq in [m for m in module.modules() if isinstance(m, nn.Sequential)]:
        for i in range(len(seq) - 1):
            conv, bn = seq[i], seq[i + 1]
            if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                seq[i] = fuse_conv_bn_eval(conv, bn)
                seq[i + 1] = nn.Identity()
    return module


class _ChannelsLastGrad(torch.autograd.Function):
    """The identity; its backward hands the gradient on in channels-last memory. The gradient `torch.cat`'s
    backward gives each input is a channel slice of the output's, strided in every layout, and
    `upsample_bilinear2d`'s backward on such a slice takes a slow generic path (9-10x the time of the same
    values, bit for bit, in channels-last memory: ~45 ms of a cpu-preset training step on one thread)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        return x.view_as(x)

    @staticmethod
    def backward(ctx, g: torch.Tensor) -> torch.Tensor:
        return g.contiguous(memory_format=torch.channels_last)


def _channels_last_grad(x: torch.Tensor) -> torch.Tensor:
    """x itself; in training (a graph being built) its gradient arrives in channels-last memory."""
    return _ChannelsLastGrad.apply(x) if torch.is_grad_enabled() and x.requires_grad else x


class ToolSegmenter(nn.Module):
    """(A, B_obs: B,6,S,S) -> B,1,S,S logits of the tool's visible mask in B: a 3-level U-Net."""

    def __init__(self, width: int = 16) -> None:
        super().__init__()
        w = width
        self.enc0 = nn.Sequential(ConvBNReLU(2 * IN_CHANNELS, w, 3), ConvBNReLU(w, w, 3))
        self.enc1 = nn.Sequential(ConvBNReLU(w, 2 * w, 3, 2), ConvBNReLU(2 * w, 2 * w, 3))
        self.enc2 = nn.Sequential(ConvBNReLU(2 * w, 2 * w, 3, 2), ConvBNReLU(2 * w, 2 * w, 3))
        self.dec1 = ConvBNReLU(4 * w, 2 * w, 3)
        self.dec0 = ConvBNReLU(3 * w, w, 3)
        self.out = nn.Conv2d(w, 1, 1)
        self.up = nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False)

    def forward(self, A: torch.Tensor, B_obs: torch.Tensor) -> torch.Tensor:
        x = torch.cat((A, B_obs), dim=1).contiguous(memory_format=torch.channels_last)
        f0 = self.enc0(x)
        f1 = self.enc1(f0)
        f2 = self.enc2(f1)
        d1 = self.dec1(torch.cat((_channels_last_grad(self.up(f2)), f1), dim=1))
        d0 = self.dec0(torch.cat((_channels_last_grad(self.up(d1)), f0), dim=1))
        return self.out(d0)


class VisualEncoder(nn.Module):
    """(A: B,6,S,S, B_obs: B,6,S,S) -> (B,L,D visual tokens, L = (S/8)^2; B,1,S,S tool-mask logits of the
    object focus, or None without one)."""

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
        self.segmenter = ToolSegmenter() if cfg.focus == "seg" else None

    def _check(self, x: torch.Tensor, name: str) -> None:
        S = self.crop_px
        if x.dim() != 4 or tuple(x.shape[1:]) != (IN_CHANNELS, S, S):
            raise ValueError(f"{name}: expected B,{IN_CHANNELS},{S},{S} crops, got {tuple(x.shape)}")

    def forward(self, A: torch.Tensor, B_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        self._check(A, "A (rendered crops)")
        self._check(B_obs, "B (observed crops)")
        if A.shape[0] != B_obs.shape[0]:
            raise ValueError(f"A and B: batch sizes differ ({A.shape[0]} vs {B_obs.shape[0]})")
        n = A.shape[0]
        mask_logits = None
        if self.segmenter is not None:
            mask_logits = self.segmenter(A, B_obs)
            B_obs = B_obs * torch.sigmoid(mask_logits).to(B_obs.dtype)
        # channels_last activations: faster convolutions on CPU (weights stay contiguous for safetensors)
        x = torch.cat((A, B_obs), dim=0).contiguous(memory_format=torch.channels_last)
        f = self.encode_single(x)
        f = self.encode_pair(torch.cat((f[:n], f[n:]), dim=1).contiguous(memory_format=torch.channels_last))
        tokens = self.proj(f).flatten(2).transpose(1, 2)  # B,L,D
        return tokens + self.pos_embed.to(tokens.dtype), mask_logits
