"""`make_model(encoder, preset, hand_spec)`: the refiner factory (names map to modules in
`kinefuse.models.registry`)."""

from __future__ import annotations

import torch

from kinefuse.models.config import RefinerConfig
from kinefuse.models.refiner import Refiner

__all__ = ["make_model", "model_from_config"]


def make_model(encoder: str, preset: str, hand_spec=None, seed: int | None = 0, **overrides) -> Refiner:
    """Build a refiner.

    Args:
        encoder: a registered encoder (`kinefuse.models.registry.encoder_names()`: "vonly", "naive",
            "finger_mlp", "joint16", "kinefuse", and any added with `register_encoder`).
        preset: size preset ("smoke", "cpu", "paper").
        hand_spec: kinefuse.hand.HandSpec giving the haptic layout; None loads our hand (`load_hand()`).
        seed: seed of the weight initialisation (None: torch's global generator as it is).
        **overrides: RefinerConfig fields to change (e.g. masked_modalities=("ft",)).

    Returns:
        Refiner in training mode, float32, on CPU.
    """
    if hand_spec is None:
        from kinefuse.hand import load_hand

        hand_spec = load_hand()
    return model_from_config(RefinerConfig.from_preset(encoder, preset, hand_spec, **overrides), seed)


def model_from_config(cfg: RefinerConfig, seed: int | None = 0) -> Refiner:
    """Rebuild a refiner from its config (e.g. a checkpoint's config.json), weights freshly initialised."""
    if seed is None:
        return Refiner(cfg)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return Refiner(cfg)
