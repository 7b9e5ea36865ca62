"""Joint tokenisation shared by every haptic encoder (paper, section III-C, "Joint tokenization").

z_j = W2 GELU(LN(W1 x_j)) + e_finger(finger(j)) + e_pos(index_in_finger(j)), x_j the flattened TAUxC history
of joint j. Sizes come from the config's hand layout (any number of fingers and joints per finger).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from kinefuse.models.layers import mask_to_bias

if TYPE_CHECKING:  # the config is only annotated here: no import cycle with models.config
    from kinefuse.models.config import RefinerConfig

__all__ = ["JointTokenizer", "HapticEncoder"]


class JointTokenizer(nn.Module):
    """B,J,TAU,C haptics -> B,J,D joint tokens."""

    def __init__(self, cfg: RefinerConfig) -> None:
        super().__init__()
        D = cfg.dim
        self.shape = (cfg.n_joints, cfg.tau, cfg.n_channels)
        self.mlp = nn.Sequential(
            nn.Linear(cfg.haptic_features, D), nn.LayerNorm(D), nn.GELU(), nn.Linear(D, D)
        )
        self.finger_emb = nn.Embedding(cfg.n_fingers, D)
        self.pos_emb = nn.Embedding(cfg.max_joints_per_finger, D)
        nn.init.normal_(self.finger_emb.weight, std=0.02)
        nn.init.normal_(self.pos_emb.weight, std=0.02)
        self.register_buffer(
            "joint_finger", torch.tensor(cfg.joint_finger, dtype=torch.long), persistent=False
        )
        self.register_buffer(
            "joint_index", torch.tensor(cfg.joint_index_in_finger, dtype=torch.long), persistent=False
        )

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        if h.dim() != 4 or tuple(h.shape[1:]) != self.shape:
            raise ValueError(f"haptics: expected B,{','.join(map(str, self.shape))}, got {tuple(h.shape)}")
        z = self.mlp(h.flatten(2))
        return z + self.finger_emb(self.joint_finger) + self.pos_emb(self.joint_index)


class HapticEncoder(nn.Module):
    """Base of the haptic encoders: `forward(h: B,J,TAU,C normalised) -> B,n_tokens,D`.

    Subclasses set `n_tokens` and build on `self.tokenizer`.
    """

    n_tokens: int

    def __init__(self, cfg: RefinerConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.tokenizer = JointTokenizer(cfg)
        jf = torch.tensor(cfg.joint_finger, dtype=torch.long)
        # J,J additive mask M_finger: 0 where two joints share a finger, -inf elsewhere.
        self.register_buffer("finger_mask", mask_to_bias(jf[:, None] == jf[None, :]), persistent=False)

    def ffn_dim(self) -> int:
        return max(1, round(self.cfg.ffn_mult * self.cfg.dim))

    def transformer_layers(self, n: int) -> nn.ModuleList:
        """`n` transformer layers of the configured width, heads, feed-forward size and dropout."""
        from kinefuse.models.layers import TransformerLayer

        c = self.cfg
        return nn.ModuleList(TransformerLayer(c.dim, c.heads, self.ffn_dim(), c.dropout) for _ in range(n))

    def intra_tokens(self, h: torch.Tensor) -> torch.Tensor:
        """B,J,TAU,C -> B,J,D after the finger-masked layers `self.intra` (built by the subclass)."""
        z = self.tokenizer(h)
        for layer in self.intra:
            z, _ = layer(z, self.finger_mask)
        return z
