"""A decompressed copy of a training split for fast pair rendering.

Reading one 640x480 frame from the compressed episode files costs about 20 ms (rgb, depth and mask), which
caps a rendering worker at ~50 pairs/s. The cache holds the split's images uncompressed in memory-mapped
`.npy` files (rgb uint8, depth float16 — steps of 0.05 %, 0.15 mm at 30 cm, under the sensor noise — and mask
uint8) beside the small per-frame arrays, so a pair reads its frame in well under a millisecond from the page
cache. It is built once per dataset and split (keyed by the manifest's hash) under `DATA/.cache/`, written to
a temporary folder and renamed, and shared by every run on that data.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

from kinefuse.fileio import atomic_write_json

CACHE_DIR = ".cache"
SMALL = ("K", "T_cam_obj", "T_cam_palm", "haptics", "joint_pos")


def cache_path(data: Path, split: str) -> Path:
    digest = hashlib.sha256((Path(data) / "manifest.json").read_bytes()).hexdigest()[:12]
    return Path(data) / CACHE_DIR / f"frames-{split}-{digest}"


def build_cache(frames, data: Path, split: str, hand=None, progress: bool = True) -> Path:
    """Write the cache of a FrameDataset (if absent) and return its folder.

    With `hand`, the frame-only geometry of the auxiliary losses is cached too: fingertip centres and hand
    surface points in the camera frame (they do not depend on the hypothesis) and the object's image box.
    """
    from tqdm import tqdm

    final = cache_path(data, split)
    if (final / "index.json").is_file():
        return final
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", dir=final.parent))
    try:
        first = frames[0]
        n, (H, W) = len(frames), tuple(first["rgb"].shape[:2])
        rgb = np.lib.format.open_memmap(tmp / "rgb.npy", "w+", np.uint8, (n, H, W, 3))
        depth = np.lib.format.open_memmap(tmp / "depth.npy", "w+", np.float16, (n, H, W))
        mask = np.lib.format.open_memmap(tmp / "mask.npy", "w+", np.uint8, (n, H, W))
        small = {k: np.empty((n, *first[k].shape), np.float32) for k in SMALL}
        for i in tqdm(range(n), desc=f"cache {split} frames", disable=not progress, file=sys.stderr):
            fr = frames[i]
            rgb[i], depth[i], mask[i] = fr["rgb"].numpy(), fr["depth"].numpy(), fr["mask"].numpy()
            for k in SMALL:
                small[k][i] = fr[k].numpy()
        for a in (rgb, depth, mask):
            a.flush()
        if hand is not None:
            small.update(frame_geometry(hand, small["joint_pos"], small["T_cam_palm"]))
        small["box"] = np.array([_box(mask[i]) for i in range(n)], np.float32)
        np.savez(tmp / "small.npz", **small)
        atomic_write_json(tmp / "index.json", {"frames": n, "height": H, "width": W, "split": split})
        try:
            os.rename(tmp, final)
        except OSError:  # another process finished first: keep theirs
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def _box(mask: np.ndarray) -> tuple[int, int, int, int]:
    from kinefuse.data.augment import object_box

    return object_box(mask) or (-1, -1, -1, -1)


def frame_geometry(hand, joint_pos: np.ndarray, T_cam_palm: np.ndarray) -> dict[str, np.ndarray]:
    """Fingertip centres (N,F,3) and hand collision points (N,P,3) in the camera frame, m."""
    from kinefuse.train.pairs import HAND_POINTS

    q = np.asarray(joint_pos, np.float64)
    R, t = np.asarray(T_cam_palm[:, :3, :3], np.float64), np.asarray(T_cam_palm[:, None, :3, 3], np.float64)
    tips = np.asarray(hand.tip_positions(q), np.float64)
    pts = np.asarray(hand.collision_points(q, n_points=HAND_POINTS, seed=0), np.float64)
    return {
        "tips_cam": (tips @ R.transpose(0, 2, 1) + t).astype(np.float32),
        "hand_pts_cam": (pts @ R.transpose(0, 2, 1) + t).astype(np.float32),
    }


class CachedFrames(torch.utils.data.Dataset):
    """The frames of a cache folder with FrameDataset's item keys (rgb, depth, mask, K, T_cam_obj, T_cam_palm,
    haptics, joint_pos) plus the cached geometry (box; tips_cam, hand_pts_cam when built with a hand), opened
    lazily per process. Images are read-only memory-mapped numpy views (depth float16), not tensors."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        small = np.load(self.folder / "small.npz")
        self.small = {k: torch.from_numpy(small[k]) for k in small.files}
        self.n = len(self.small["K"])
        self._maps: dict | None = None

    def __len__(self) -> int:
        return self.n

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_maps": None}  # memory maps are reopened in each worker

    def __getitem__(self, i: int) -> dict:
        if self._maps is None:
            self._maps = {
                k: np.load(self.folder / f"{k}.npy", mmap_mode="r") for k in ("rgb", "depth", "mask")
            }
        item = {k: v[i] for k, v in self.small.items()}
        for k, mm in self._maps.items():  # read-only views: callers copy only the window they need
            item[k] = mm[i]
        return item
