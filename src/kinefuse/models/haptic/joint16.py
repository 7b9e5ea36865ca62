"""Joint-level haptic encoder, "16-token" in the paper (Fig. 3c): no pooling, all J joint tokens kept.

`intra_layers` self-attention layers with the block-diagonal finger mask, then `inter_layers` with full
attention over all joints.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from kinefuse.models.haptic.tokenizer import HapticEncoder

if TYPE_CHECKING:  # the config is only annotated here: no import cycle with models.config
    from kinefuse.models.config import RefinerConfig


class Joint16Encoder(HapticEncoder):
    """B,J,TAU,C -> B,J,D."""

    def __init__(self, cfg: RefinerConfig) -> None:
        super().__init__(cfg)
        self.n_tokens = cfg.n_joints
        self.intra = self.transformer_layers(cfg.intra_layers)
        self.inter = self.transformer_layers(cfg.inter_layers)
        self.norm = nn.LayerNorm(cfg.dim)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        z = self.intra_tokens(h)
        for layer in self.inter:
            z, _ = layer(z)
        return self.norm(z)
