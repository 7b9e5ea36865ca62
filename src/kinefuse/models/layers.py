"""Transformer building blocks written out so that attention logits can take an additive bias (masks, the
Graphormer finger-pair bias) and attention weights can be captured.

Shapes: B batch, N tokens, D width, H heads.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["MultiHeadAttention", "TransformerLayer", "mask_to_bias"]


def mask_to_bias(allowed: torch.Tensor) -> torch.Tensor:
    """Boolean "may attend" mask (...xNqxNk) -> additive float bias (0 where allowed, -inf elsewhere).

    Every query row must allow at least one key, otherwise its softmax would be NaN.
    """
    if not bool(allowed.any(-1).all()):
        raise ValueError("attention mask: every query must be allowed to attend to at least one key")
    bias = torch.zeros(allowed.shape, dtype=torch.float32, device=allowed.device)
    return bias.masked_fill(~allowed, float("-inf"))


def _sdpa(q, k, v, bias: torch.Tensor | None, p_drop: float) -> torch.Tensor:
    """torch's fused attention; bfloat16 on the CPU runs it in float32 and casts back. There the bf16 flash
    attention is the slower one: its backward took ~13 ms a call against ~1.4 ms in float32 (cpu preset,
    batch 32, AVX512-BF16), and float32 is the more exact. Any other dtype or device: unchanged."""
    if q.dtype == torch.bfloat16 and q.device.type == "cpu":
        with torch.autocast("cpu", enabled=False):
            mask = None if bias is None else bias.float()
            q32, k32, v32 = q.float(), k.float(), v.float()
            y = F.scaled_dot_product_attention(q32, k32, v32, attn_mask=mask, dropout_p=p_drop)
        return y.to(q.dtype)
    mask = None if bias is None else bias.to(q.dtype)
    return F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=p_drop)


class MultiHeadAttention(nn.Module):
    """Multi-head self-attention with an optional additive logit bias and optional weight capture.

    softmax(Q K^T / sqrt(d_head) + bias) V. Without capture and without a bias that needs gradients, it runs
    torch's fused `scaled_dot_product_attention`; otherwise the explicit softmax, so gradients reach the bias.
    """

    def __init__(self, dim: int, heads: int, dropout: float = 0.0) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"MultiHeadAttention: dim {dim} not divisible by heads {heads}")
        self.dim, self.heads, self.head_dim = dim, heads, dim // heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.out = nn.Linear(dim, dim)
        self.dropout = dropout

    def forward(
        self, x: torch.Tensor, bias: torch.Tensor | None = None, need_weights: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Self-attention.

        Args:
            x: B,N,D tokens.
            bias: additive logits broadcastable to B,H,N,N (e.g. N,N mask or H,N,N learned bias), or None.
            need_weights: also return the attention probabilities.

        Returns:
            (B,N,D output, B,H,N,N probabilities before dropout or None).
        """
        Bsz, N, _ = x.shape
        q, k, v = self.qkv(x).view(Bsz, N, 3, self.heads, self.head_dim).permute(2, 0, 3, 1, 4).unbind(0)
        p_drop = self.dropout if self.training else 0.0
        weights = None
        if not need_weights and (bias is None or not bias.requires_grad):
            y = _sdpa(q, k, v, bias, p_drop)
        else:
            logits = (q @ k.transpose(-1, -2)) * self.head_dim**-0.5
            if bias is not None:
                logits = logits + bias.to(logits.dtype)
            weights = logits.softmax(dim=-1)
            y = F.dropout(weights, p_drop, self.training) @ v
        y = y.transpose(1, 2).reshape(Bsz, N, self.dim)
        return self.out(y), weights


class TransformerLayer(nn.Module):
    """One transformer encoder layer (attention + GELU feed-forward), pre- or post-norm.

    Post-norm (norm_first=False) is torch's `nn.TransformerEncoderLayer` default, as FoundationPose's refiner
    heads use; pre-norm is used for the stacked haptic layers.
    """

    def __init__(self, dim: int, heads: int, ffn_dim: int, dropout: float = 0.0, norm_first: bool = True):
        super().__init__()
        self.attn = MultiHeadAttention(dim, heads, dropout)
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.ffn = nn.Sequential(
            nn.Linear(dim, ffn_dim), nn.GELU(), nn.Dropout(dropout), nn.Linear(ffn_dim, dim)
        )
        self.drop = nn.Dropout(dropout)
        self.norm_first = norm_first

    def forward(
        self, x: torch.Tensor, bias: torch.Tensor | None = None, need_weights: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """x: B,N,D; bias: broadcastable to B,H,N,N. Returns (B,N,D, B,H,N,N weights or None)."""
        if self.norm_first:
            a, w = self.attn(self.norm1(x), bias, need_weights)
            x = x + self.drop(a)
            return x + self.drop(self.ffn(self.norm2(x))), w
        a, w = self.attn(x, bias, need_weights)
        x = self.norm1(x + self.drop(a))
        return self.norm2(x + self.drop(self.ffn(x))), w
