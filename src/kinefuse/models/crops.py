"""Render-and-compare crops (FoundationPose-style): a square window around the hypothesis, 6 channels each.

Window: centred on the projection of the hypothesis' translation, half-side r = fx * diameter * crop_ratio / 2
/ t_z px (the object's size at the hypothesis depth), resampled to S x S (`geometry.crop_transform`, exact
pixel centres); K_crop = S_map @ K. A = the object alone rendered at T~ straight into the window
(`render.HypothesisRenderer`), B = the observed RGB-D warped into it (bilinear RGB, nearest depth). Each crop
is [RGB/255, XYZ] with XYZ = (backproject(K_crop, depth) - t~) / mesh radius, zeroed where the depth is
invalid (0) or the point is far (|XYZ| > 2).
"""

from __future__ import annotations

import time

import cv2
import numpy as np
import torch

from kinefuse.errors import InputError
from kinefuse.geometry import backproject, crop_transform

__all__ = ["crop_windows", "xyz_map", "warp_observed", "make_crops", "CROP_RATIO", "XYZ_FAR"]

CROP_RATIO = 1.2  # window side = diameter * CROP_RATIO at the hypothesis depth
XYZ_FAR = 2.0  # normalised points farther than this from the hypothesis centre are zeroed

MIN_DEPTH_M = 1e-3  # (m) a hypothesis centre closer to the camera plane than this cannot be rendered


def renderable(T) -> bool:
    """True when every pose in T (4x4 or Bx4x4, numpy or torch) is finite with its centre in front of the
    camera (t_z > MIN_DEPTH_M): what make_crops accepts as a hypothesis."""
    a = np.asarray(T.detach().cpu() if hasattr(T, "detach") else T, dtype=np.float64).reshape(-1, 4, 4)
    return bool(np.all(np.isfinite(a)) and np.all(a[:, 2, 3] > MIN_DEPTH_M))


def _np(x, name: str, dtype=np.float64) -> np.ndarray:
    a = x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
    return a.astype(dtype, copy=False)


def crop_windows(K, T_hyp, diameter: float, crop_px: int, crop_ratio: float = CROP_RATIO):
    """Crop windows for hypotheses.

    Args:
        K: 3,3 or B,3,3 camera intrinsics, px.
        T_hyp: 4,4 or B,4,4 hypotheses `T_cam_obj`, m.
        diameter: object diameter, m.
        crop_px: output side S, px.
        crop_ratio: window side / diameter at the hypothesis depth.

    Returns:
        (center_uv B,2 px, radius_px B, S_map B,3,3 image->crop pixel map, K_crop B,3,3), float64 numpy.
    """
    K = _np(K, "K").reshape(-1, 3, 3)
    T = _np(T_hyp, "T_hyp").reshape(-1, 4, 4)
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(T))):
        raise InputError("K / T_hyp: contain NaN or inf")
    if not (np.isfinite(diameter) and diameter > 0):
        raise InputError(f"tool diameter: must be > 0 m, got {diameter!r}")
    if not (np.isfinite(crop_ratio) and crop_ratio > 0):
        raise InputError(f"crop_ratio: must be > 0, got {crop_ratio!r}")
    K = np.broadcast_to(K, (len(T), 3, 3)) if len(K) == 1 else K
    if len(K) != len(T):
        raise InputError(f"K ({len(K)}) and T_hyp ({len(T)}): batch sizes differ")
    t = T[:, :3, 3]
    if np.any(t[:, 2] <= MIN_DEPTH_M):
        raise InputError("T_hyp: hypothesis centre not in front of the camera (t_z <= 1 mm)")
    h = np.einsum("bij,bj->bi", K, t)
    center = h[:, :2] / h[:, 2:]
    radius = K[:, 0, 0] * diameter * crop_ratio / 2.0 / t[:, 2]
    S_map = crop_transform(center, radius, int(crop_px))
    return center, radius, S_map, S_map @ K


def xyz_map(
    depth_m: torch.Tensor, K_crop: torch.Tensor, t_hyp: torch.Tensor, radius_m: float
) -> torch.Tensor:
    """Normalised XYZ channels of crops.

    Args:
        depth_m: B,S,S z-depth, m (0 = invalid).
        K_crop: B,3,3 crop intrinsics.
        t_hyp: B,3 hypothesis translations, m.
        radius_m: mesh radius, m.

    Returns:
        B,3,S,S (points - t_hyp) / radius, zero where depth is invalid or the norm exceeds XYZ_FAR.
    """
    pts = backproject(K_crop, depth_m)  # B,S,S,3
    xyz = (pts - t_hyp[:, None, None, :]) / radius_m
    bad = (depth_m <= 0) | ~torch.isfinite(depth_m) | (xyz.norm(dim=-1) > XYZ_FAR)
    return xyz.masked_fill(bad[..., None], 0.0).permute(0, 3, 1, 2)


def subimage_map(u0: float, v0: float) -> np.ndarray:
    """3x3 map from sub-image pixels to the pixels of the image it was cut from at (u0, v0)."""
    return np.array([[1.0, 0.0, u0], [0.0, 1.0, v0], [0.0, 0.0, 1.0]])


def warp_observed(rgb: np.ndarray, depth: np.ndarray, S_map: np.ndarray, crop_px: int):
    """Warp one observed image into a crop window: RGB bilinear (uint8), depth nearest, 0 outside."""
    M = S_map[:2].astype(np.float64)
    size = (crop_px, crop_px)
    rgb_c = cv2.warpAffine(
        rgb, M, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
    )
    d_c = cv2.warpAffine(
        depth, M, size, flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0
    )
    return rgb_c, d_c


def make_crops(
    rgb,
    depth,
    K,
    T_hyp,
    tool,
    crop_px: int,
    *,
    crop_ratio: float = CROP_RATIO,
    renderer=None,
    offset_uv: tuple[int, int] | None = None,
    timings: dict | None = None,
    windows: tuple | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Rendered and observed 6-channel crops for a batch of hypotheses.

    Args:
        rgb: H,W,3 uint8 (one image shared by all hypotheses) or B,H,W,3.
        depth: H,W float m (0 = invalid) or B,H,W.
        K: 3,3 or B,3,3 intrinsics, px.
        T_hyp: 4,4 or B,4,4 hypotheses `T_cam_obj`, m.
        tool: kinefuse.objects.Tool (mesh, diameter, radius).
        crop_px: crop side S, px.
        crop_ratio: window side / diameter at the hypothesis depth (1.2).
        renderer: HypothesisRenderer for this tool and size (default: the cached one).
        offset_uv: (u0, v0) when rgb/depth are a sub-image of the camera image starting at that pixel (K still
            describes the full image); the crops are then identical to those of the full image wherever the
            window lies inside the sub-image.
        timings: if a dict, wall times (ms) are appended to its lists "render" and "crop" (warp, XYZ maps).
        windows: `crop_windows(K, T_hyp, tool.diameter, crop_px, crop_ratio)` when the caller has it already
            (the training pairs cut their sub-image with it), so it is not computed twice.

    Returns:
        (A B,6,S,S rendered at T_hyp, B_obs B,6,S,S observed, K_crop B,3,3), float32 torch on CPU;
        channels [R, G, B in 0..1, X, Y, Z normalised].
    """
    from kinefuse.models.render import get_renderer

    rgb = rgb.detach().cpu().numpy() if isinstance(rgb, torch.Tensor) else np.asarray(rgb)
    depth = _np(depth, "depth", np.float32)
    if rgb.dtype != np.uint8:
        raise InputError(f"rgb: expected uint8, got {rgb.dtype}")
    if rgb.ndim not in (3, 4) or rgb.shape[-1] != 3:
        raise InputError(f"rgb: expected H,W,3 or B,H,W,3, got {rgb.shape}")
    if depth.shape != rgb.shape[:-1]:
        raise InputError(f"depth: shape {depth.shape} does not match rgb {rgb.shape}")
    if windows is None:
        windows = crop_windows(K, T_hyp, tool.diameter, crop_px, crop_ratio)
    center, radius, S_map, K_crop = windows
    n = len(K_crop)
    if rgb.ndim == 4 and len(rgb) not in (1, n):
        raise InputError(f"rgb: batch {len(rgb)} does not match {n} hypotheses")
    T = _np(T_hyp, "T_hyp").reshape(-1, 4, 4)
    if renderer is None:
        renderer = get_renderer(tool, crop_px)
    elif renderer.size_px != crop_px:
        raise InputError(f"renderer: renders {renderer.size_px} px crops, crop_px is {crop_px}")
    t0 = time.perf_counter()
    rgb_r, depth_r = renderer.render(K_crop, T)
    t1 = time.perf_counter()
    rgb_o = np.empty_like(rgb_r)
    depth_o = np.empty_like(depth_r)
    for i in range(n):
        j = 0 if rgb.ndim == 3 or len(rgb) == 1 else i
        img, dep = (rgb, depth) if rgb.ndim == 3 else (rgb[j], depth[j])
        S_src = S_map[i] if offset_uv is None else S_map[i] @ subimage_map(*offset_uv)
        rgb_o[i], depth_o[i] = warp_observed(img, dep, S_src, crop_px)
    Kc = torch.from_numpy(K_crop).float()
    t = torch.from_numpy(T[:, :3, 3]).float()
    # rendered and observed in one pass (elementwise per pixel: the same values as two, half the op overhead)
    col = torch.from_numpy(np.concatenate((rgb_r, rgb_o))).permute(0, 3, 1, 2).float().div_(255.0)
    xyz = xyz_map(
        torch.from_numpy(np.concatenate((depth_r, depth_o))),
        Kc.repeat(2, 1, 1),
        t.repeat(2, 1),
        float(tool.radius),
    )
    A, B_obs = torch.cat((col, xyz), dim=1).split(n)
    if timings is not None:
        timings.setdefault("render", []).append((t1 - t0) * 1e3)
        timings.setdefault("crop", []).append((time.perf_counter() - t1) * 1e3)
    return A, B_obs, Kc
