"""Presets, all in one place (docs/architecture.md, "Presets"); one meaning per name:

- `PRESETS` (`get_preset`): the refiner's size, smoke / cpu / paper (`kinefuse train --preset`, `make_model`).
- `DATA_PRESETS`: whole datasets for `kinefuse generate --preset`: paper-data (the paper's), hard (held
  motion with hidden windows).
- `EXPERIMENT_PRESETS`: `kinefuse experiment --preset smoke|cpu|paper`: the refiner size of the same name, the
  dataset it generates (`PAPER_DATA`, `CPU_DATA`, a tiny one for smoke) and the lengths of its stages.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field


@dataclass(frozen=True)
class ModelPreset:
    """Size of the refiner network.

    Attributes:
        name: preset name.
        crop_px: side of the square render-and-compare crop (pixels).
        tokens_side: side of the stride-8 visual token grid (tokens = tokens_side**2).
        dim: token width D.
        heads: attention heads in every transformer layer.
    """

    name: str
    crop_px: int
    tokens_side: int
    dim: int
    heads: int

    def __post_init__(self) -> None:
        if self.crop_px % 8 or self.crop_px // 8 != self.tokens_side:
            raise ValueError(f"preset {self.name}: crop_px {self.crop_px} must be 8 x tokens_side")
        if self.dim % self.heads:
            raise ValueError(f"preset {self.name}: dim {self.dim} not divisible by heads {self.heads}")

    @property
    def n_visual_tokens(self) -> int:
        return self.tokens_side**2

    def to_dict(self) -> dict:
        return asdict(self)


PRESETS: dict[str, ModelPreset] = {
    "smoke": ModelPreset("smoke", crop_px=32, tokens_side=4, dim=32, heads=2),
    "cpu": ModelPreset("cpu", crop_px=64, tokens_side=8, dim=128, heads=4),
    "paper": ModelPreset("paper", crop_px=160, tokens_side=20, dim=512, heads=4),
}


def get_preset(name: str) -> ModelPreset:
    """Return the preset called `name`, or raise InputError listing the known ones."""
    from kinefuse.errors import InputError

    try:
        return PRESETS[name]
    except KeyError:
        raise InputError(f"--preset {name!r}: unknown preset (choose from {', '.join(PRESETS)})") from None


# Presets of whole datasets: flags of `kinefuse generate` they set (explicit arguments override them).
DATA_PRESETS: dict[str, dict] = {
    # The paper's dataset (section IV, "Simulation"): ~2,000 clean and ~1,000 occluded training frames in
    # episodes of 150 frames (14 clean + 7 occluded = 2,100 + 1,050), plus a validation and a held-out test
    # split from their own seed streams (3 and 6 episodes, a third of them occluded); the pencil, generate's
    # default tool.
    "paper-data": dict(episodes=21, frames=150, occluders="mixed", val_episodes=3, test_episodes=6),
    # The hard benchmark (issue 31, docs/simulation.md "The hard benchmark"): the fingers alone hold and move
    # the tool ("held"), 200-frame episodes (the paper tracks 149 steps), two thirds of each split with 1-2
    # hidden windows (a moving occluder hides most of the tool for 1-2 s while the fingers keep moving it), a
    # third clean; val and test from their own seed streams of the dataset seed 31 (no other preset's). The
    # pencil unless --objects says otherwise. ~10 minutes with --workers 2 on the 2-core dev machine.
    "hard": dict(
        episodes=40,
        frames=200,
        occluders="mixed-windows",
        occluded_fraction=2.0 / 3.0,
        motion="held",
        val_episodes=6,
        test_episodes=8,
        seed=31,
    ),
}


@dataclass(frozen=True)
class ExperimentPreset:
    """Sizes and lengths of one experiment.

    Attributes:
        name: preset name.
        model_preset: refiner size (a name in PRESETS; the shipped presets use their own name).
        data: keyword arguments of `kinefuse.data.generate.generate` (see DATA_PRESETS, PAPER_DATA).
        pretrain_epochs, haptic_epochs, finetune_epochs: stage lengths (epochs of the training split).
        frozen_epochs: stage-2 epochs with the visual backbone frozen.
        batch_size, workers: training batch and rendering workers.
        ratios: synthetic occlusion ratios of the evaluations.
        ablation_ratios: occlusion ratios of the haptic ablations.
        perframe_frames: held-out frames in the per-frame evaluation.
        seq_max_frames: frames tracked per held-out episode (None = all).
        qualitative_steps: tracking steps shown in the qualitative strips.
        manip_encoders: models whose tracker drives the manipulation policy (--with-manipulation); None: all.
        manip_episodes: manipulation episodes per seed and occlusion ratio; manip_max_steps: their length.
        manip_tolerance: (cms, degs, episodes) of the noise-tolerance grid.
        pairs: `kinefuse.train.pairs.PairConfig` fields of every image stage (occlusion curriculum, fine
            hypotheses).
        patience: early stopping of the image stages (validations without a better val ADD; 0 = never).
    """

    name: str
    model_preset: str
    data: dict
    pretrain_epochs: float
    haptic_epochs: float
    finetune_epochs: float
    frozen_epochs: float
    batch_size: int = 32
    workers: int = 1
    ratios: tuple[float, ...] = (0.0, 0.1, 0.3, 0.5, 0.7, 0.9)
    ablation_ratios: tuple[float, ...] = (0.0, 0.5, 0.9)
    perframe_frames: int = 200
    seq_max_frames: int | None = None
    qualitative_steps: tuple[int, ...] = (0, 10, 20, 35)
    val_every: int = 500
    manip_encoders: tuple[str, ...] | None = None  # None: every model of the run (Table II in full)
    manip_episodes: int = 3
    manip_max_steps: int = 300
    manip_tolerance: tuple = ((0.0, 1.0, 2.0, 4.0, 8.0), (0.0, 10.0, 20.0, 40.0, 80.0), 4)
    pairs: dict = field(default_factory=dict)
    patience: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


# The paper's dataset (kinefuse generate --preset paper-data) at the D435i's 640x480, generated by 2 workers.
PAPER_DATA = {**DATA_PRESETS["paper-data"], "width": 640, "height": 480, "workers": 2}

# The cpu preset's dataset: many short episodes for variety (the refiner generalises with episodes, not
# frames: docs/training.md), 90-frame held-out episodes for tracking; ~9 GB, plus a ~19 GB frame cache.
CPU_DATA = {**PAPER_DATA, "episodes": 120, "frames": 90, "val_episodes": 6, "test_episodes": 10, "seed": 12}

EXPERIMENT_PRESETS: dict[str, ExperimentPreset] = {
    "smoke": ExperimentPreset(
        "smoke",
        "smoke",
        data=dict(
            episodes=2,
            frames=8,
            val_episodes=1,
            test_episodes=2,
            occluders="mixed",
            occluded_fraction=0.5,
            width=96,
            height=72,
        ),
        pretrain_epochs=2,
        haptic_epochs=2,
        finetune_epochs=2,
        frozen_epochs=1,
        batch_size=4,
        workers=0,
        perframe_frames=3,
        qualitative_steps=(0, 2, 4, 6),
        val_every=10**6,
        manip_episodes=1,
        manip_max_steps=6,
        manip_tolerance=((0.0, 2.0), (0.0, 20.0), 1),
    ),
    # The shipped pair's recipe (docs/training.md): object focus, half the pairs synthetically occluded,
    # best-validation checkpoints; ~4,000 pretrain steps (12 epochs of 10,800 frames), ~1,000 per fine-tune.
    "cpu": ExperimentPreset(
        "cpu",
        "cpu",
        data=CPU_DATA,
        pretrain_epochs=12,
        haptic_epochs=4,
        finetune_epochs=3,
        frozen_epochs=1,
        batch_size=32,
        workers=1,
        pairs=dict(occluded_share=0.5),
        patience=4,
    ),
    "paper": ExperimentPreset(
        "paper",
        "paper",
        data=PAPER_DATA,
        pretrain_epochs=100,
        haptic_epochs=40,
        finetune_epochs=20,
        frozen_epochs=3,
        batch_size=32,
        workers=4,
    ),
}
