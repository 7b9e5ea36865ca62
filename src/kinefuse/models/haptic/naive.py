"""Naive haptic encoder: all joints in one token (paper Fig. 3a).

It shares the joint tokenisation: the J joint tokens (B,J,D) are concatenated (B,J*D) and linearly projected
to a single token (B,1,D). With the tokenisation's first layer this is a (factorised) linear projection of the
concatenated joint features, as the paper describes, while keeping the finger and position embeddings.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from kinefuse.models.haptic.tokenizer import HapticEncoder

if TYPE_CHECKING:  # the config is only annotated here: no import cycle with models.config
    from kinefuse.models.config import RefinerConfig


class NaiveEncoder(HapticEncoder):
    """B,J,TAU,C -> B,1,D."""

    def __init__(self, cfg: RefinerConfig) -> None:
        super().__init__(cfg)
        self.n_tokens = 1
        self.proj = nn.Linear(cfg.n_joints * cfg.dim, cfg.dim)
        self.norm = nn.LayerNorm(cfg.dim)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        z = self.tokenizer(h)
        return self.norm(self.proj(z.flatten(1)))[:, None, :]
