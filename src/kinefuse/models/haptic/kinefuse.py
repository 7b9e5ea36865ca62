"""KineFuse's Finger Graph Encoder (paper section III-C, Fig. 3d).

joint tokens -> `intra_layers` self-attention layers with the block-diagonal finger mask (a joint attends only
to joints of its own finger) -> learned cross-attention pooling, one learnable query per finger over that
finger's joints only (J -> F tokens) -> `inter_layers` Graphormer-style layers whose attention logits get a
per-head additive bias B (F,F,H) = MLP(pair_features), the URDF-derived finger-pair features.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from kinefuse.models.haptic.tokenizer import HapticEncoder
from kinefuse.models.layers import mask_to_bias

if TYPE_CHECKING:  # the config is only annotated here: no import cycle with models.config
    from kinefuse.models.config import RefinerConfig


class FingerPool(nn.Module):
    """Cross-attention pooling B,J,D -> B,F,D; finger k's query sees only finger k's joints.

    f_k = q_k + Attn(q_k, LN(z_j : finger(j) = k)), then f_k + FFN(LN(f_k)).
    """

    def __init__(self, cfg: RefinerConfig, ffn_dim: int) -> None:
        super().__init__()
        D, H = cfg.dim, cfg.heads
        self.heads, self.head_dim = H, D // H
        self.queries = nn.Parameter(torch.randn(cfg.n_fingers, D) * 0.02)
        self.norm_kv = nn.LayerNorm(D)
        self.q = nn.Linear(D, D)
        self.kv = nn.Linear(D, 2 * D)
        self.out = nn.Linear(D, D)
        self.norm_ffn = nn.LayerNorm(D)
        self.ffn = nn.Sequential(nn.Linear(D, ffn_dim), nn.GELU(), nn.Linear(ffn_dim, D))
        jf = torch.tensor(cfg.joint_finger, dtype=torch.long)
        allowed = torch.arange(cfg.n_fingers)[:, None] == jf[None, :]  # F,J
        self.register_buffer("pool_mask", mask_to_bias(allowed), persistent=False)

    def forward(self, z: torch.Tensor, need_weights: bool = False):
        """z: B,J,D -> (B,F,D, B,H,F,J weights or None)."""
        Bsz, J, D = z.shape
        F = self.queries.shape[0]
        q = self.q(self.queries).view(F, self.heads, self.head_dim).transpose(0, 1)  # H,F,d
        k, v = self.kv(self.norm_kv(z)).view(Bsz, J, 2, self.heads, self.head_dim).permute(2, 0, 3, 1, 4)
        logits = (q @ k.transpose(-1, -2)) * self.head_dim**-0.5 + self.pool_mask.to(q.dtype)  # B,H,F,J
        w = logits.softmax(-1)
        f = self.queries + self.out((w @ v).transpose(1, 2).reshape(Bsz, F, D))
        f = f + self.ffn(self.norm_ffn(f))
        return f, (w if need_weights else None)


class GraphBias(nn.Module):
    """Per-head attention bias from finger-pair features: F,F,P -> H,F,F (an MLP per pair)."""

    def __init__(self, cfg: RefinerConfig) -> None:
        super().__init__()
        self.register_buffer("pair_features", torch.tensor(cfg.pair_features, dtype=torch.float32))
        self.mlp = nn.Sequential(
            nn.Linear(cfg.n_pair_features, cfg.bias_hidden), nn.GELU(), nn.Linear(cfg.bias_hidden, cfg.heads)
        )

    def forward(self) -> torch.Tensor:
        return self.mlp(self.pair_features).permute(2, 0, 1)


class KineFuseEncoder(HapticEncoder):
    """B,J,TAU,C -> B,F,D."""

    def __init__(self, cfg: RefinerConfig) -> None:
        super().__init__(cfg)
        self.n_tokens = cfg.n_fingers
        D, ffn = cfg.dim, self.ffn_dim()
        self.intra = self.transformer_layers(cfg.intra_layers)
        self.pool = FingerPool(cfg, ffn)
        self.graph_bias = GraphBias(cfg)
        self.inter = self.transformer_layers(cfg.inter_layers)
        self.norm = nn.LayerNorm(D)

    def finger_tokens(self, h: torch.Tensor) -> torch.Tensor:
        """B,J,TAU,C -> B,F,D pooled finger tokens, before the graph layers."""
        return self.pool(self.intra_tokens(h))[0]

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        f = self.finger_tokens(h)
        bias = self.graph_bias()  # H,F,F
        for layer in self.inter:
            f, _ = layer(f, bias)
        return self.norm(f)
