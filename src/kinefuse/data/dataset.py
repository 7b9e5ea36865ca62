"""Torch dataset over the frames of episode files, read lazily.

`FrameDataset` indexes (episode, frame) pairs from the manifest (or the files' metadata) without reading any
image; each worker process opens the HDF5 files it needs on first use and keeps at most `max_open_files` of
them open. Nothing but one frame's images and the episode's small per-frame arrays (joint state, poses: ~100
kB) is ever in memory.

What is read is verified first: the sha256 of every episode file the dataset serves (those of its split) is
checked against the dataset's manifest when it is opened, so a corrupt or modified file (a flipped byte in an
image included) is refused before a training step or an evaluation runs (~1 s per GB). Episode files given
directly, without a manifest, have no checksum to compare with; their layout is checked when they are opened.

Splits come from the manifest (or each file's `split` attribute): "train", "val", "test"; `kinefuse generate`
derives the three splits from disjoint seed streams, so test episodes never share a seed with training ones.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from kinefuse import schema as S
from kinefuse.data import io
from kinefuse.data.haptics import haptic_tensor, haptic_tensors
from kinefuse.errors import InputError
from kinefuse.haptic_layout import TAU


class FrameDataset(torch.utils.data.Dataset):
    """One item per (episode, frame).

    Args:
        source: a dataset folder (with `manifest.json`), or a list of episode files and/or dataset folders.
        split: "train", "val", "test", or None for every episode.
        tau: haptic history length (camera-rate steps).
        max_open_files: HDF5 files each process keeps open (least recently used are closed).
        verify: check the sha256 checksums of the selected episodes against the manifest before use (reads
            each of their files once); False skips it.

    Items (dicts of tensors; floats are float32, as models use):
        rgb (H, W, 3) uint8; depth (H, W) float32 m (0 = invalid); mask (H, W) uint8 0/1;
        visible_fraction () float32; K (3, 3) px; T_cam_obj (4, 4), T_cam_palm (4, 4) (m);
        haptics (J, tau, 7) (channels of kinefuse.haptic_layout.CHANNELS); joint_pos (J,) rad;
        timestamp () float64 s; object (str); episode (str, the episode id); episode_index (int, position in
        `self.episodes`); frame (int).
    """

    def __init__(
        self,
        source: str | os.PathLike | Sequence[str | os.PathLike],
        split: str | None = "train",
        tau: int = TAU,
        max_open_files: int = 8,
        verify: bool = True,
    ):
        if split is not None and split not in S.SPLITS:
            raise InputError(f"split: {split!r} is not one of {', '.join(S.SPLITS)} (or None for all)")
        if not isinstance(tau, int) or tau < 1:
            raise InputError(f"tau: must be an integer >= 1, got {tau!r}")
        if not isinstance(max_open_files, int) or max_open_files < 1:
            raise InputError(f"max_open_files: must be an integer >= 1, got {max_open_files!r}")
        self.split, self.tau, self.max_open_files = split, tau, max_open_files
        sources = [source] if isinstance(source, str | os.PathLike) else list(source)
        if not sources:
            raise InputError("source: no dataset folder or episode file given")
        records: list[dict] = []
        for src in sources:
            records.extend(_records(Path(src)))
        self.episodes = [r for r in records if split is None or r["split"] == split]
        if not self.episodes:
            raise InputError(f"source: no episodes in split {split!r} under {', '.join(map(str, sources))}")
        if verify:
            for r in self.episodes:
                if "sha256" in r:  # listed in a manifest
                    io.check_episode_files(r["path"].parent, [r])
        self._offsets = np.cumsum([0] + [r["frames"] for r in self.episodes])
        self._readers: OrderedDict[Path, io.EpisodeReader] = OrderedDict()
        self._pid = os.getpid()

    def __len__(self) -> int:
        return int(self._offsets[-1])

    def locate(self, index: int) -> tuple[int, int]:
        """(episode position, frame) of a flat index."""
        if not -len(self) <= index < len(self):
            raise IndexError(f"FrameDataset index {index} out of range ({len(self)} frames)")
        index %= len(self)
        k = int(np.searchsorted(self._offsets, index, side="right") - 1)
        return k, int(index - self._offsets[k])

    def _reader(self, path: Path) -> io.EpisodeReader:
        if self._pid != os.getpid():  # forked into a DataLoader worker: never share the parent's handles
            self._readers = OrderedDict()
            self._pid = os.getpid()
        r = self._readers.get(path)
        if r is None:
            r = io.EpisodeReader(path)
            self._readers[path] = r
            while len(self._readers) > self.max_open_files:
                self._readers.popitem(last=False)[1].close()
        self._readers.move_to_end(path)
        return r

    def __getitem__(self, index: int) -> dict:
        k, t = self.locate(int(index))
        rec = self.episodes[k]
        r = self._reader(rec["path"])
        if r.n_frames != rec["frames"]:
            raise InputError(f"{rec['path']}: {r.n_frames} frames, the manifest says {rec['frames']}")
        low = r.lowdim()
        h = haptic_tensor(
            low[S.JOINT_POS], low[S.JOINT_VEL], low[S.CONTACT], low[S.FORCE], low[S.FT_AVAILABLE], t, self.tau
        )
        f32 = torch.float32
        return {
            "rgb": torch.from_numpy(r.image(S.RGB, t)),
            "depth": torch.from_numpy(r.image(S.DEPTH, t)),
            "mask": torch.from_numpy(r.image(S.MASK, t)),
            "visible_fraction": torch.tensor(float(low[S.VISIBLE_FRACTION][t]), dtype=f32),
            "K": torch.from_numpy(r.K).to(f32),
            "T_cam_obj": torch.from_numpy(low[S.T_CAM_OBJ][t]).to(f32),
            "T_cam_palm": torch.from_numpy(r.T_cam_palm).to(f32),
            "haptics": torch.from_numpy(h),
            "joint_pos": torch.from_numpy(low[S.JOINT_POS][t]).to(f32),
            "timestamp": torch.tensor(float(low[S.TIMESTAMPS][t]), dtype=torch.float64),
            "object": rec["object"],
            "episode": rec["episode_id"],
            "episode_index": k,
            "frame": t,
        }

    def close(self) -> None:
        """Close every open file of this process."""
        while self._readers:
            self._readers.popitem()[1].close()

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_readers"] = OrderedDict()  # open files never travel to another process
        return state

    def __del__(self) -> None:
        try:
            if self._pid == os.getpid():
                self.close()
        except Exception:
            pass


def _records(src: Path) -> list[dict]:
    """Episode records (with an absolute `path`) of a dataset folder or a single episode file."""
    if src.is_dir():
        manifest = io.read_manifest(src)
        out = []
        for e in manifest["episodes"]:
            p = src / e["file"]
            if not p.is_file():
                raise InputError(f"{p}: listed in the manifest but missing")
            out.append({**e, "path": p.resolve()})
        return out
    if src.is_file():
        with io.EpisodeReader(src) as r:
            attrs, n = r.attrs, r.n_frames
        return [
            {
                "file": src.name,
                "episode_id": attrs.get(S.ATTR_EPISODE_ID, src.stem),
                "split": attrs.get(S.ATTR_SPLIT, "train"),
                "seed": attrs[S.ATTR_SEED],
                "object": attrs[S.ATTR_OBJECT_NAME],
                "occluded": S.is_occluded(attrs),
                "frames": n,
                "path": src.resolve(),
            }
        ]
    raise InputError(f"{src}: no such dataset folder or episode file")


def episode_frames(path: Path, tau: int = TAU):
    """Frames of one episode file as numpy dicts (rgb, depth, mask, K, T_cam_obj, haptics), read lazily."""
    with io.EpisodeReader(path) as r:
        low = r.lowdim()
        haptics = haptic_tensors(low, tau=tau)
        for t in range(r.n_frames):
            yield {
                "rgb": r.image(S.RGB, t),
                "depth": r.image(S.DEPTH, t),
                "mask": r.image(S.MASK, t),
                "K": r.K,
                "T_cam_obj": low[S.T_CAM_OBJ][t],
                "haptics": haptics[t],
                "frame": t,
            }
