"""Augmentation shared by training and evaluation.

Synthetic rectangular occlusion follows the paper's protocol (section IV-A, "Occlusion protocol"): a rectangle
covering a given ratio of the object region, centred around it, blanks the RGB-D input. Evaluation draws the
masks from a seed derived from (seed, episode, frame), so every model sees exactly the same masks; training
draws the ratio uniformly in [0, 0.9].

Force-channel domain randomisation (section III-E, "Data and augmentation"): multiplicative scale, additive
offset, Gaussian noise and stochastic dropout of whole F/T sensors (force zeroed, ft_available set to 0, the
paper's sensor-failure case).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from kinefuse.haptic_layout import CH_FORCE, CH_FT_AVAILABLE

EVAL_SEED = 0  # evaluation hypotheses and occlusion masks: the same for every model


def object_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """Bounding box (u0, v0, u1, v1), end-exclusive, of the non-zero pixels of an HxW mask; None if empty."""
    vs, us = np.nonzero(mask)
    if us.size == 0:
        return None
    return int(us.min()), int(vs.min()), int(us.max()) + 1, int(vs.max()) + 1


def occlusion_rect(
    box: tuple[int, int, int, int], ratio: float, rng: np.random.Generator, image_hw: tuple[int, int]
) -> tuple[int, int, int, int]:
    """A rectangle covering about `ratio` of the area of `box`, centred around the box.

    The aspect ratio is drawn log-uniformly in [1/2, 2] and the centre uniformly within the middle half of the
    box, so the occluder always sits on the object region. Returns (u0, v0, u1, v1), end-exclusive, clipped to
    the image.
    """
    if not 0.0 <= ratio <= 1.0:
        raise ValueError(f"occlusion ratio {ratio} outside [0, 1]")
    u0, v0, u1, v1 = box
    bw, bh = max(u1 - u0, 1), max(v1 - v0, 1)
    area = ratio * bw * bh
    aspect = float(np.exp(rng.uniform(np.log(0.5), np.log(2.0))))
    w = min(np.sqrt(area * aspect), bw)
    h = min(area / max(w, 1e-9), bh)
    w = min(area / max(h, 1e-9), bw)  # re-grow width when height hit the box
    cu = u0 + bw * rng.uniform(0.25, 0.75)
    cv = v0 + bh * rng.uniform(0.25, 0.75)
    cu = float(np.clip(cu, u0 + w / 2, u1 - w / 2))
    cv = float(np.clip(cv, v0 + h / 2, v1 - h / 2))
    H, W = image_hw
    ru0, rv0 = int(np.clip(round(cu - w / 2), 0, W)), int(np.clip(round(cv - h / 2), 0, H))
    ru1, rv1 = int(np.clip(round(cu + w / 2), 0, W)), int(np.clip(round(cv + h / 2), 0, H))
    return ru0, rv0, ru1, rv1


def apply_occlusion(
    rgb: np.ndarray, depth_m: np.ndarray, rect: tuple[int, int, int, int], fill_rgb: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Blank `rect` of an HxWx3 uint8 image and an HxW depth map (depth 0 = invalid). Returns new arrays."""
    u0, v0, u1, v1 = rect
    rgb, depth_m = rgb.copy(), depth_m.copy()
    rgb[v0:v1, u0:u1] = fill_rgb.astype(rgb.dtype)
    depth_m[v0:v1, u0:u1] = 0.0
    return rgb, depth_m


def eval_occlusion_rng(seed: int, episode: int, frame: int, ratio: float) -> np.random.Generator:
    """The generator for the evaluation mask of one frame: identical for every model that is evaluated."""
    return np.random.default_rng([seed, episode, frame, round(ratio * 1000)])


def occlude_frame(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    mask: np.ndarray,
    ratio: float,
    rng: np.random.Generator,
    box: tuple[int, int, int, int] | None = None,
) -> tuple[np.ndarray, np.ndarray, tuple[int, int, int, int] | None]:
    """Occlude `ratio` of the object region given by `mask` (HxW) with a grey rectangle.

    Returns (rgb, depth_m, rect); rect is None (inputs returned unchanged) when the ratio is 0
    or the object is not visible. `box` (u0, v0, u1, v1) is the mask's bounding box when already known
    (u0 < 0 marks an invisible object).
    """
    box = object_box(mask) if box is None else (None if box[0] < 0 else box)
    if ratio <= 0.0 or box is None:
        return rgb, depth_m, None
    rect = occlusion_rect(box, ratio, rng, rgb.shape[:2])
    fill = rng.integers(40, 216, size=3)
    out_rgb, out_depth = apply_occlusion(rgb, depth_m, rect, fill)
    return out_rgb, out_depth, rect


@dataclass(frozen=True)
class ForceAugment:
    """Force-channel domain randomisation; all draws per sample and per F/T joint.

    Attributes:
        scale: multiplicative scale range.
        offset_N: standard deviation of the additive offset (N).
        noise_N: standard deviation of per-step Gaussian noise (N).
        dropout: probability that an F/T sensor is dropped for the whole window (force 0, ft_available 0).
    """

    scale: tuple[float, float] = (0.8, 1.2)
    offset_N: float = 0.05
    noise_N: float = 0.02
    dropout: float = 0.1

    def __post_init__(self) -> None:
        if not (0 < self.scale[0] <= self.scale[1]):
            raise ValueError(f"ForceAugment.scale {self.scale} must be 0 < lo <= hi")
        if self.offset_N < 0 or self.noise_N < 0 or not 0 <= self.dropout <= 1:
            raise ValueError("ForceAugment: offset_N and noise_N must be >= 0 and dropout in [0, 1]")

    def __call__(self, h: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Randomise the force channels of a haptic tensor h: ...xJxTAUx7 (raw units). Returns a new array."""
        h = np.array(h, dtype=np.float32, copy=True)
        avail = h[..., :1, CH_FT_AVAILABLE] > 0.5  # ...xJx1: the sensor exists in this window
        lead = h.shape[:-2]  # ...xJ
        scale = rng.uniform(*self.scale, size=lead + (1, 1))
        offset = rng.normal(0.0, self.offset_N, size=lead + (1, 3))
        noise = rng.normal(0.0, self.noise_N, size=h[..., CH_FORCE].shape)
        force = h[..., CH_FORCE] * scale + offset + noise
        keep = avail & (rng.random(size=lead + (1,)) >= self.dropout)
        h[..., CH_FORCE] = np.where(keep[..., None], force, 0.0)
        h[..., CH_FT_AVAILABLE] = np.where(keep, h[..., CH_FT_AVAILABLE], 0.0)
        return h


def rgbd_noise(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    rng: np.random.Generator,
    rgb_std: float = 4.0,
    depth_std_m: float = 0.001,
) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian noise on an HxWx3 uint8 image and on the valid pixels of an HxW depth map (m)."""
    noisy = np.clip(rgb.astype(np.float32) + rng.normal(0.0, rgb_std, rgb.shape), 0, 255).astype(np.uint8)
    valid = depth_m > 0
    d = depth_m + np.where(valid, rng.normal(0.0, depth_std_m, depth_m.shape), 0.0)
    return noisy, np.where(valid, np.maximum(d, 0.0), 0.0).astype(np.float32)


def occluded_frames(frames: Iterable[dict], ratio: float, seed: int, episode: int) -> Iterable[dict]:
    """Yield frames with the evaluation occlusion of `ratio` applied to rgb and depth (using the GT mask)."""
    for t, frame in enumerate(frames):
        if ratio > 0:
            rng = eval_occlusion_rng(seed, episode, t, ratio)
            rgb, depth, _ = occlude_frame(frame["rgb"], frame["depth"], frame["mask"], ratio, rng)
            frame = {**frame, "rgb": rgb, "depth": depth}
        yield frame
