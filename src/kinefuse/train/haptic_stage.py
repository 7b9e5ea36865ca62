"""Stage 1 of the training schedule (`kinefuse train --stage haptic`, section III-E): the haptic encoder
with a haptic-only pose head that predicts the tool's pose in the palm frame from the haptic tensor alone.

A refiner with touch channels (`RefinerConfig.touch`) reads each fingertip against the pair's hypothesis, so
its stage-1 head predicts what the refiner's heads predict: the correction that takes the hypothesis to the
truth (the egocentric deltas, `correction_loss`), from touch alone. Stage 2 then starts from an encoder
whose tokens already carry that correction.

The head is training scaffolding: a stage-1 run saves the normaliser, the haptic encoder and this head, and
stage 2 (`--haptic-init`) takes only the encoder and the normaliser from it.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from kinefuse.geometry.rotations import matrix_to_rot6d, rot6d_to_matrix
from kinefuse.geometry.se3 import make_T, transform_points

__all__ = [
    "HapticOnly",
    "HapticPoseHead",
    "correction_loss",
    "haptic_stage_loss",
    "mean_palm_translation",
    "validate_correction",
]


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
    """The refiner's normaliser and haptic encoder with the stage-1 head; saved as a stage-1 run.

    A gated refiner with touch channels has a haptic-only branch of its own that proposes the correction from
    touch (`Refiner.haptic_update`): that branch is the stage-1 head, so stage 2 (`--haptic-init`) starts
    with it trained, not only the encoder.
    """

    def __init__(self, refiner: nn.Module) -> None:
        super().__init__()
        self.normalizer = refiner.normalizer
        self.haptic = refiner.haptic
        self.own_branch = bool(refiner.cfg.gated and refiner.cfg.touch)
        if self.own_branch:
            self.haptic_head, self.haptic_out = refiner.haptic_head, refiner.haptic_out
        else:
            self.head = HapticPoseHead(refiner.cfg.dim)
        self._refiner = [refiner]  # not a submodule: only the haptic pieces are trained and saved

    def forward(self, haptics: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(translation in units of the 1 cm bound, 6D rotation) from the haptics alone."""
        refiner = self._refiner[0]
        tokens = refiner.haptic_tokens(haptics)
        if not self.own_branch:
            return self.head(tokens)
        dt, dr6d = refiner.haptic_update(tokens)
        return dt / refiner.cfg.trans_norm_m, dr6d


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


def correction_loss(head_out, batch: dict, model_pts: torch.Tensor, n: float) -> dict:
    """Stage-1 loss of a touch refiner: the refiner's pose loss on the hypothesis correction (translation in
    units of n, 6D rotation; `kinefuse.train.losses.pose_loss`) plus the corrected pose's ADD (units of n)."""
    from kinefuse.geometry import egocentric_update
    from kinefuse.train.losses import add_loss, pose_loss

    t_pred, r_pred = head_out
    dt = t_pred * n
    T_hyp, T_gt = batch["T_hyp"].to(dt), batch["T_gt"].to(dt)
    pose = pose_loss(dt, r_pred, T_hyp, T_gt, n)
    add = add_loss(egocentric_update(T_hyp, dt, rot6d_to_matrix(r_pred)), T_gt, model_pts, n)
    return {"pose": pose, "add": add, "loss": pose + add}


@torch.no_grad()
def validate_correction(module: HapticOnly, frames, tool, hand, n_frames: int, seed: int = 0) -> dict:
    """Held-out score of a touch stage 1: ADD (cm) and long-axis angle (deg) of `n_frames` validation frames'
    hypotheses (the trainer's ranges, fixed seeds) before and after the haptic-only correction; one pass, so
    the "after one iteration" figure is the same. Keys as `kinefuse.train.trainer.validate`'s."""
    from kinefuse.geometry import egocentric_update
    from kinefuse.geometry.metrics import add_cm, axis_error_deg
    from kinefuse.train.pairs import PairConfig, PairDataset, collate

    pairs = PairDataset(frames, tool, hand, 8, 1.0, PairConfig(render=False), touch=True)
    idx = np.unique(np.linspace(0, len(frames) - 1, min(n_frames, len(frames))).astype(int))
    b = collate([pairs[(int(i), seed * 1_000_003 + k)] for k, i in enumerate(idx)])
    was = module.training
    module.eval()
    t, r = module(b["haptics"].float())
    module.train(was)
    n = module._refiner[0].cfg.trans_norm_m
    T = egocentric_update(b["T_hyp"], (t * n).double(), rot6d_to_matrix(r.double())).numpy()
    H, G = b["T_hyp"].numpy(), b["T_gt"].numpy()
    pts = tool.model_points
    after = float(np.mean(add_cm(T, G, pts)))
    return {
        "val_add_cm_unrefined": float(np.mean(add_cm(H, G, pts))),
        "val_add_cm_it1": after,
        "val_add_cm": after,
        "val_axis_deg_unrefined": float(np.mean(axis_error_deg(H, G, tool.axis))),
        "val_axis_deg": float(np.mean(axis_error_deg(T, G, tool.axis))),
    }


def mean_palm_translation(frames) -> torch.Tensor:
    """Mean tool position in the palm frame over the training split (m), the stage-1 head's offset."""
    from kinefuse import schema as S
    from kinefuse.data.io import EpisodeReader

    ts = []
    for e in frames.episodes:
        with EpisodeReader(e["path"]) as r:
            ts.append((np.linalg.inv(r.T_cam_palm) @ r.lowdim()[S.T_CAM_OBJ])[:, :3, 3])
    return torch.as_tensor(np.concatenate(ts).mean(0), dtype=torch.float32)
