"""A decompressed copy of a training split for fast pair rendering.

Reading one 640x480 frame from the compressed episode files costs about 20 ms (rgb, depth and mask), which
caps a rendering worker at ~50 pairs/s. The cache holds the split's images uncompressed in memory-mapped
`.npy` files (rgb uint8, depth float16 — steps of 0.05 %, 0.15 mm at 30 cm, under the sensor noise — and mask
uint8) beside the small per-frame arrays, so a pair reads its frame in well under a millisecond from the page
cache. It is built once per dataset and split (keyed by the manifest's hash) under `DATA/.cache/`, written to
a temporary folder and renamed, and shared by every run on that data.

Its `index.json` records the size and sha256 of each of its files; every reuse checks them first (about 1 s
per GB), and a cache that differs (a file modified, truncated or missing, or a cache from before the
checksums) is discarded and rebuilt from the episode files, which the manifest's checksums protect, with a
one-line note on stderr: training never reads a cache other than the one it built.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

from kinefuse.fileio import atomic_write_json, file_sha256

CACHE_DIR = ".cache"
SMALL = ("K", "T_cam_obj", "T_cam_palm", "haptics", "joint_pos")
CACHE_FILES = ("rgb.npy", "depth.npy", "mask.npy", "small.npz")  # each stamped in index.json


def cache_path(data: Path, split: str) -> Path:
    digest = hashlib.sha256((Path(data) / "manifest.json").read_bytes()).hexdigest()[:12]
    return Path(data) / CACHE_DIR / f"frames-{split}-{digest}"


def build_cache(frames, data: Path, split: str, hand=None, progress: bool = True) -> Path:
    """Write the cache of a FrameDataset (if absent) and return its folder.

    With `hand`, the frame-only geometry of the auxiliary losses is cached too: fingertip centres and hand
    surface points in the camera frame (they do not depend on the hypothesis) and the object's image box.
    Processes sharing the data folder build it once (a file lock); a cache that differs from its index is
    rebuilt, and the temporary folders a killed builder left are removed.
    """
    final = cache_path(data, split)
    if (final / "index.json").is_file() and cache_problem(final) is None:
        return final
    final.parent.mkdir(parents=True, exist_ok=True)
    # one builder at a time: a second process waits here and then finds the cache built; the lock goes with
    # its holder, so a killed builder's leftovers (its temporary folder) are swept by the next one
    with open(final.parent / f".{final.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if (final / "index.json").is_file():
            why = cache_problem(final)
            if why is None:
                return final
            print(f"kinefuse: frame cache {final}: {why}; rebuilding it", file=sys.stderr)
            _discard(final)
        for stale in final.parent.glob(f".{final.name}.*"):
            if stale.is_dir():
                shutil.rmtree(stale, ignore_errors=True)
        return _build(frames, final, split, hand, progress)


def _build(frames, final: Path, split: str, hand, progress: bool) -> Path:
    """Write the cache into a temporary folder beside `final` and rename it into place."""
    from tqdm import tqdm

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
        del rgb, depth, mask  # close the memory maps before hashing what they wrote
        files = {name: _stamp(tmp / name) for name in CACHE_FILES}
        index = {"frames": n, "height": H, "width": W, "split": split, "files": files}
        atomic_write_json(tmp / "index.json", index)
        try:
            os.rename(tmp, final)
        except OSError:  # another process finished first: keep theirs
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def _stamp(path: Path) -> dict:
    return {"bytes": path.stat().st_size, "sha256": file_sha256(path)}


def cache_problem(folder: Path) -> str | None:
    """Why a cache folder differs from what its index.json recorded when it was built; None when every file
    has its recorded size and sha256."""
    folder = Path(folder)
    try:
        files = json.loads((folder / "index.json").read_text(encoding="utf-8")).get("files")
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
        return "unreadable index.json"
    if not isinstance(files, dict):
        return "no checksums in index.json (built by an older kinefuse)"
    for name in CACHE_FILES:
        p, want = folder / name, files.get(name)
        if not isinstance(want, dict):
            return f"no checksum of {name} in index.json"
        if not p.is_file():
            return f"{name} is missing"
        if p.stat().st_size != want.get("bytes"):
            return f"{name} is {p.stat().st_size} B, its index says {want.get('bytes')} B"
        if file_sha256(p) != want.get("sha256"):
            return f"{name} differs from its sha256 in index.json (modified or corrupt)"
    return None


def _discard(folder: Path) -> None:
    """Remove a cache folder: renamed away first, so that no process finds it half deleted."""
    gone = folder.with_name(f".{folder.name}.discarded-{os.getpid()}")
    try:
        os.rename(folder, gone)
    except OSError:  # another process moved it already
        return
    shutil.rmtree(gone, ignore_errors=True)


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
