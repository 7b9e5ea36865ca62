"""FingerMLP haptic encoder (paper Fig. 3b): a per-finger MLP, then cross-finger self-attention, no bias.

Each finger's joint tokens are concatenated (zero-padded to the longest finger) and mapped by that finger's
own two-layer MLP to one token; `inter_layers` plain transformer layers mix the F finger tokens.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch
from torch import nn

from kinefuse.models.haptic.tokenizer import HapticEncoder

if TYPE_CHECKING:  # the config is only annotated here: no import cycle with models.config
    from kinefuse.models.config import RefinerConfig


def finger_gather_index(cfg: RefinerConfig) -> torch.Tensor:
    """F, max_joints_per_finger index into the joints; padding slots point at index J (a zero token)."""
    idx = torch.full((cfg.n_fingers, cfg.max_joints_per_finger), cfg.n_joints, dtype=torch.long)
    for j, (f, k) in enumerate(zip(cfg.joint_finger, cfg.joint_index_in_finger, strict=True)):
        idx[f, k] = j
    return idx


class FingerMLPEncoder(HapticEncoder):
    """B,J,TAU,C -> B,F,D."""

    def __init__(self, cfg: RefinerConfig) -> None:
        super().__init__(cfg)
        F, M, D = cfg.n_fingers, cfg.max_joints_per_finger, cfg.dim
        self.n_tokens = F
        self.register_buffer("gather_index", finger_gather_index(cfg), persistent=False)
        # Per-finger weights, applied with one batched matmul over fingers.
        self.w1 = nn.Parameter(torch.empty(F, M * D, D))
        self.b1 = nn.Parameter(torch.zeros(F, D))
        self.w2 = nn.Parameter(torch.empty(F, D, D))
        self.b2 = nn.Parameter(torch.zeros(F, D))
        for w in (self.w1, self.w2):
            bound = 1.0 / math.sqrt(w.shape[1])
            nn.init.uniform_(w, -bound, bound)
        self.act = nn.GELU()
        self.layers = self.transformer_layers(cfg.inter_layers)
        self.norm = nn.LayerNorm(D)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        z = self.tokenizer(h)  # B,J,D
        z = torch.cat((z, z.new_zeros(z.shape[0], 1, z.shape[2])), dim=1)
        x = z[:, self.gather_index].flatten(2)  # B,F,M*D
        x = self.act(torch.einsum("bfi,fio->bfo", x, self.w1) + self.b1)
        x = torch.einsum("bfi,fio->bfo", x, self.w2) + self.b2
        for layer in self.layers:
            x, _ = layer(x)
        return self.norm(x)
