"""Joint-level haptic encoder, "16-token" in the paper (Fig. 3c): no pooling, all J joint tokens kept.

`intra_layers` self-attention layers with the block-diagonal finger mask, then `inter_layers` with full
attention over all joints.
"""

from __future__ import annotations

import torch
from torch import nn

from kinefuse.models.config import RefinerConfig
from kinefuse.models.haptic.tokenizer import HapticEncoder
from kinefuse.models.layers import TransformerLayer


class Joint16Encoder(HapticEncoder):
    """B,J,TAU,C -> B,J,D."""

    def __init__(self, cfg: RefinerConfig) -> None:
        super().__init__(cfg)
        self.n_tokens = cfg.n_joints
        D = cfg.dim
        self.intra = nn.ModuleList(
            TransformerLayer(D, cfg.heads, self.ffn_dim(), cfg.dropout) for _ in range(cfg.intra_layers)
        )
        self.inter = nn.ModuleList(
            TransformerLayer(D, cfg.heads, self.ffn_dim(), cfg.dropout) for _ in range(cfg.inter_layers)
        )
        self.norm = nn.LayerNorm(D)

    def intra_tokens(self, h: torch.Tensor) -> torch.Tensor:
        """B,J,TAU,C -> B,J,D after the finger-masked layers."""
        z = self.tokenizer(h)
        for layer in self.intra:
            z, _ = layer(z, self.finger_mask)
        return z

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        z = self.intra_tokens(h)
        for layer in self.inter:
            z, _ = layer(z)
        return self.norm(z)
