"""The two-stage schedule's optimisation pieces (paper section III-E, "Two-stage training").

- Parameter groups: the visual backbone at the base learning rate, the haptic branch at `haptic_lr_mult`
  (2.5x) the base rate, everything else (fusion heads) at the base rate.
- Frozen warm-up: during the first `frozen_epochs` epochs of stage 2 the visual backbone gets no updates
  (its group's learning rate is 0, its parameters do not require gradients and it runs in eval mode, so
  AdamW's weight decay and moments and the normalisation statistics leave it bit-for-bit unchanged).
- Learning rate: linear warm-up then cosine decay, as a multiplier on every group's base rate.
- Deterministic sample order: the order of epoch e is a permutation drawn from (seed, e), and every sample's
  randomness (pose perturbation, augmentation) comes from a generator seeded by (seed, epoch, position), so a
  resumed run draws exactly what the uninterrupted run would have.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import torch


def param_groups(
    model: torch.nn.Module, base_lr: float, haptic_lr_mult: float, weight_decay: float
) -> list[dict]:
    """AdamW groups named "visual", "haptic" and "heads"; empty groups are left out.

    The model's visual backbone is `model.visual` and its haptic branch `model.haptic` (absent or None for
    V-only); every other parameter belongs to the heads.
    """
    visual = getattr(model, "visual", None)
    haptic = getattr(model, "haptic", None)
    vis_ids = {id(p) for p in visual.parameters()} if visual is not None else set()
    hap_ids = {id(p) for p in haptic.parameters()} if haptic is not None else set()
    groups = {"visual": [], "haptic": [], "heads": []}
    for p in model.parameters():
        key = "visual" if id(p) in vis_ids else "haptic" if id(p) in hap_ids else "heads"
        groups[key].append(p)
    mult = {"visual": 1.0, "haptic": haptic_lr_mult, "heads": 1.0}
    return [
        {
            "name": k,
            "params": v,
            "lr": base_lr * mult[k],
            "base_lr": base_lr * mult[k],
            "weight_decay": weight_decay,
        }
        for k, v in groups.items()
        if v
    ]


def lr_factor(step: int, total_steps: int, warmup_steps: int) -> float:
    """Linear warm-up over `warmup_steps`, then cosine decay to 5 % of the base rate at `total_steps`."""
    if warmup_steps > 0 and step < warmup_steps:
        return (step + 1) / warmup_steps
    span = max(total_steps - warmup_steps, 1)
    progress = min(max(step - warmup_steps, 0) / span, 1.0)
    return 0.05 + 0.95 * 0.5 * (1.0 + math.cos(math.pi * progress))


def apply_schedule(
    optimizer: torch.optim.Optimizer,
    model: torch.nn.Module,
    step: int,
    total_steps: int,
    warmup_steps: int,
    frozen_until_step: int,
) -> float:
    """Set every group's learning rate for `step`; freeze or thaw the visual backbone. Returns the factor.

    Call it after `model.train()`: a frozen backbone is put back in eval mode here.
    """
    factor = lr_factor(step, total_steps, warmup_steps)
    frozen = step < frozen_until_step
    visual = getattr(model, "visual", None)
    if visual is not None:
        for p in visual.parameters():
            p.requires_grad_(not frozen)
        if frozen:
            visual.eval()  # normalisation statistics stay put too
    for g in optimizer.param_groups:
        g["lr"] = 0.0 if (frozen and g.get("name") == "visual") else g["base_lr"] * factor
    return factor


def epoch_order(n_items: int, seed: int, epoch: int) -> np.ndarray:
    """The sample order of one epoch: a permutation drawn from (seed, epoch)."""
    return np.random.default_rng([seed, epoch, 0x5EED]).permutation(n_items)


def sample_seed(seed: int, epoch: int, position: int) -> int:
    """A 63-bit seed for one sample's randomness, from (seed, epoch, position in the epoch)."""
    return int(
        np.random.SeedSequence([seed, epoch, position]).generate_state(1, np.uint64)[0] >> np.uint64(1)
    )


class ResumableBatchSampler(torch.utils.data.Sampler):
    """Batches of (item index, sample seed) from `start_step` on, epoch after epoch, without end.

    With `world_size` > 1 each rank takes its own slice of every global batch (DistributedDataParallel).
    Batches never cross an epoch boundary; the last incomplete batch of an epoch is dropped.
    """

    def __init__(
        self,
        n_items: int,
        batch_size: int,
        seed: int,
        start_step: int = 0,
        rank: int = 0,
        world_size: int = 1,
    ) -> None:
        if batch_size * world_size > n_items:
            raise ValueError(
                f"global batch {batch_size * world_size} larger than the dataset ({n_items} items)"
            )
        self.n, self.bs, self.seed, self.start = n_items, batch_size, seed, start_step
        self.rank, self.world = rank, world_size

    @property
    def steps_per_epoch(self) -> int:
        return self.n // (self.bs * self.world)

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        spe = self.steps_per_epoch
        step = self.start
        while True:
            epoch, k = divmod(step, spe)
            order = epoch_order(self.n, self.seed, epoch)
            gb = self.bs * self.world
            lo = k * gb + self.rank * self.bs
            yield [(int(order[p]), sample_seed(self.seed, epoch, p)) for p in range(lo, lo + self.bs)]
            step += 1

    def __len__(self) -> int:  # effectively endless; the trainer stops by step count
        return 2**31 - 1
