"""The refiner: hypothesis rendering and crops, visual and haptic encoders, fusion heads, factory.

model = make_model("kinefuse", "cpu", load_hand())
A, B, K_crop = make_crops(rgb, depth, K, T_hyp, tool, model.cfg.crop_px)
out = model(A, B, haptics, T_hyp)            # dt, dr6d, T_new
poses = model.refine(rgb, depth, K, T_init, haptics, tool, iterations=2)
"""

from kinefuse.models.config import HAPTIC_CHANNELS, RefinerConfig
from kinefuse.models.crops import crop_windows, make_crops, xyz_map
from kinefuse.models.factory import make_model, model_from_config
from kinefuse.models.normalize import MODALITIES, HapticNormalizer, mask_haptics
from kinefuse.models.refiner import Refiner, attention_shares
from kinefuse.models.registry import (
    HAPTIC_ENCODERS,
    display_name,
    encoder_names,
    fused_encoder_names,
    register_encoder,
)
from kinefuse.models.render import HypothesisRenderer, get_renderer


def refine(model: Refiner, rgb, depth, K, T_init, haptics, tool, iterations: int = 2, **kwargs) -> list:
    """`model.refine(...)` as a function: per-iteration poses for one frame (see Refiner.refine)."""
    return model.refine(rgb, depth, K, T_init, haptics, tool, iterations=iterations, **kwargs)


__all__ = [
    "HAPTIC_CHANNELS",
    "HAPTIC_ENCODERS",
    "MODALITIES",
    "HapticNormalizer",
    "HypothesisRenderer",
    "Refiner",
    "RefinerConfig",
    "attention_shares",
    "crop_windows",
    "display_name",
    "encoder_names",
    "fused_encoder_names",
    "get_renderer",
    "make_crops",
    "make_model",
    "mask_haptics",
    "model_from_config",
    "refine",
    "register_encoder",
    "xyz_map",
]
