"""Stage 1 of the training schedule (`kinefuse train --stage haptic`, section III-E): the haptic encoder
with a haptic-only pose head that predicts the tool's pose in the palm frame from the haptic tensor alone.

The head is training scaffolding: a stage-1 run saves the normaliser, the haptic encoder and this head, and
stage 2 (`--haptic-init`) takes only the encoder and the normaliser from it.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from kinefuse.geometry.rotations import matrix_to_rot6d, rot6d_to_matrix
from kinefuse.geometry.se3 import make_T, transform_points

__all__ = ["HapticOnly", "HapticPoseHead", "haptic_stage_loss", "mean_palm_translation"]


class HapticPoseHead(nn.Module):
    """Stage-1 head: mean-pooled haptic tokens -> the tool's pose in the palm frame (translation about the
    training set's mean, in units of the 1 cm normaliser, and the 6D rotation)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.LayerNorm(dim), nn.Linear(dim, dim), nn.GELU(), nn.Linear(dim, 9))
        self.register_buffer("t_mean", torch.zeros(3))

    def forward(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.mlp(tokens.float().mean(1))
        offset = torch.tensor([1.0, 0, 0, 0, 1.0, 0], device=out.device)
        return out[:, :3], out[:, 3:] + offset


class HapticOnly(nn.Module):
    """The refiner's normaliser and haptic encoder with the stage-1 head; saved as a stage-1 run."""

    def __init__(self, refiner: nn.Module) -> None:
        super().__init__()
        self.normalizer = refiner.normalizer
        self.haptic = refiner.haptic
        self.head = HapticPoseHead(refiner.cfg.dim)
        self._refiner = [refiner]  # not a submodule: only the haptic pieces are trained and saved

    def forward(self, haptics: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.head(self._refiner[0].haptic_tokens(haptics))


def haptic_stage_loss(head_out, batch: dict, model_pts: torch.Tensor, t_mean: torch.Tensor, n: float) -> dict:
    """Stage-1 loss: MSE on translation (units of n) and 6D rotation of T_palm_obj, plus palm-frame ADD."""
    t_pred, r_pred = head_out
    T = batch["T_palm_obj"].to(t_pred)
    lt = (t_pred - (T[:, :3, 3] - t_mean) / n).pow(2).mean()
    lr = (r_pred - matrix_to_rot6d(T[:, :3, :3])).pow(2).mean()
    T_pred = make_T(rot6d_to_matrix(r_pred), t_pred * n + t_mean)
    pts = model_pts.to(T).expand(T.shape[0], -1, -1)
    add = (transform_points(T_pred, pts) - transform_points(T, pts)).norm(dim=-1).mean() / n
    return {"pose": lt + lr, "add": add, "loss": lt + lr + add}


def mean_palm_translation(frames) -> torch.Tensor:
    """Mean tool position in the palm frame over the training split (m), the stage-1 head's offset."""
    from kinefuse import schema as S
    from kinefuse.data.io import EpisodeReader

    ts = []
    for e in frames.episodes:
        with EpisodeReader(e["path"]) as r:
            ts.append((np.linalg.inv(r.T_cam_palm) @ r.lowdim()[S.T_CAM_OBJ])[:, :3, 3])
    return torch.as_tensor(np.concatenate(ts).mean(0), dtype=torch.float32)
