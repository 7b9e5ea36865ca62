"""Typed configuration shared across stages: model presets (see DESIGN.md, "Presets")."""

from __future__ import annotations

from dataclasses import asdict, dataclass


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
