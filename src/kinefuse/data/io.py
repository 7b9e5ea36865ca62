"""Episode files (HDF5, one per episode) and the dataset manifest (`manifest.json`).

Every write is atomic (`kinefuse.fileio`): an interrupted or killed write never leaves a file under the real
name; at worst a `.NAME.tmp-*` file remains, which `kinefuse generate --resume` removes.

Layout of an episode file (docs/dataset.md): every array of `kinefuse.schema.ARRAY_SPECS` is a dataset
at the root; image stacks are chunked one frame per chunk and compressed (LZF) so that one
frame can be read without touching the others; the small per-frame arrays are stored contiguous.
Attributes sit on the root group.

Integrity (file format 2, `FILE_FORMAT`): every dataset carries an HDF5 Fletcher32 checksum, verified by HDF5
on every read of a chunk (a frame of an image stack, a whole small array), and the root attribute
`attrs_sha256` holds the sha256 of the other attributes (`attrs_digest`), verified on open: a file checks
itself without a manifest. A file without the `file_format` attribute (format 1, written before) is read as
before, unverified by itself; in a dataset folder the manifest's whole-file sha256 covers it
(docs/dataset.md, "Data protection").
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from kinefuse import schema as S
from kinefuse.errors import InputError
from kinefuse.fileio import atomic_output, atomic_write_json, file_sha256, is_temp_file

MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT = "kinefuse-dataset-manifest"

# Per-key HDF5 filter settings, measured on simulated 640x480 frames (docs/benchmarks.md, "## generate"):
# LZF writes depth in 5.5 ms/frame at 0.63 MB, gzip-1 in 23 ms at 0.74 MB (with shuffle); byte shuffle makes
# the quantised noisy depth both slower and larger under LZF, so it is off. rgb 0.05 MB, mask 0.005 MB.
_COMPRESSION: dict[str, dict[str, Any]] = {
    S.RGB: {"compression": "lzf"},
    S.MASK: {"compression": "lzf"},
    S.DEPTH: {"compression": "lzf"},
}

# The episode file format (the file's integrity, not the schema of its arrays: `schema.SCHEMA_VERSION`):
# 2 = a Fletcher32 checksum on every dataset and the attributes' sha256 (module docstring); 1 = none (no
# `file_format` attribute).
FILE_FORMAT = 2
ATTR_FILE_FORMAT = "file_format"  # int, 2; absent in format 1
ATTR_ATTRS_SHA256 = "attrs_sha256"  # str, 64 hex digits: `attrs_digest` of every other root attribute
INTEGRITY_ATTRS = (ATTR_FILE_FORMAT, ATTR_ATTRS_SHA256)
# HDF5 1.10's file format: checksummed object headers and chunk indices (a flipped bit in a chunk's index
# entry in the older format reads that chunk as zeros, which no data checksum sees); readable by HDF5 >= 1.10
LIBVER = ("v110", "v110")
# what h5py raises on a damaged file besides OSError (a flipped bit in its metadata: "Unable to synchronously
# check link existence", "incorrect metadata checksum", an address overflow...)
_H5_ERRORS = (OSError, RuntimeError, KeyError, ValueError, TypeError, IndexError)


def attrs_digest(attrs: dict) -> str:
    """sha256 of root attributes (without `attrs_sha256`), over their plain values in sorted-key JSON."""
    plain = {k: S.normalize_attr(k, v) for k, v in attrs.items() if k != ATTR_ATTRS_SHA256}
    text = json.dumps(plain, sort_keys=True, ensure_ascii=False, default=lambda o: repr(o))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# ---- episodes ----------------------------------------------------------------------------------------------
def write_episode(path: str | os.PathLike, arrays: dict[str, np.ndarray], attrs: dict) -> str:
    """Validate an episode and write it to `path` atomically; return the file's sha256.

    Args:
        path: destination, conventionally `<split>_<index:05d>.h5`.
        arrays: the arrays of `kinefuse.schema.ARRAY_SPECS` (cast to the spec dtypes on write).
        attrs: the attributes of `schema.REQUIRED_ATTRS` (and optionally `schema.OPTIONAL_ATTRS`).

    Raises:
        InputError: the episode does not match the schema (naming the key), or the folder does not exist.
    """
    path = Path(path)
    attrs = S.validate_episode(arrays, attrs, where=str(path))
    if not path.parent.is_dir():
        raise InputError(f"{path}: folder {path.parent} does not exist")
    attrs = {k: v for k, v in attrs.items() if k not in INTEGRITY_ATTRS}  # this writer's own, below
    with atomic_output(path) as tmp:
        with h5py.File(tmp, "w", track_order=True, libver=LIBVER) as f:
            for key, spec in S.ARRAY_SPECS.items():
                a = np.ascontiguousarray(arrays[key], dtype=spec.dtype)
                if spec.image:
                    chunks, filters = (1, *a.shape[1:]), _COMPRESSION[key]
                else:  # one chunk: Fletcher32 needs a chunked dataset
                    chunks, filters = tuple(max(n, 1) for n in a.shape), {}
                f.create_dataset(key, data=a, chunks=chunks, fletcher32=True, track_times=False, **filters)
            f.attrs[ATTR_FILE_FORMAT] = FILE_FORMAT
            for name, value in attrs.items():
                f.attrs[name] = value
            f.attrs[ATTR_ATTRS_SHA256] = attrs_digest(dict(f.attrs))  # of the values as stored
        digest = file_sha256(tmp)
    return digest


def reseal_attributes(path: str | os.PathLike) -> None:
    """After a deliberate edit of a format-2 episode file's attributes (with h5py), store the new attributes'
    digest (`attrs_sha256`); HDF5 keeps the datasets' Fletcher32 checksums current on every write. A format-1
    file is left as it is. Like `kinefuse data index` for a manifest: it accepts whatever the file now holds.

    Raises:
        InputError: the file is missing or not a readable HDF5 file.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: episode file does not exist")
    try:
        with h5py.File(path, "r+") as f:
            if ATTR_FILE_FORMAT in f.attrs:
                f.attrs[ATTR_ATTRS_SHA256] = attrs_digest(dict(f.attrs))
    except _H5_ERRORS as exc:
        raise InputError(f"{path}: cannot reseal the episode file ({_one_line(exc)})") from None


def _open_h5(path: Path) -> h5py.File:
    if not path.is_file():
        raise InputError(f"{path}: episode file does not exist")
    try:
        return h5py.File(path, "r")
    except _H5_ERRORS as exc:
        raise InputError(f"{path}: not a readable HDF5 episode file ({_one_line(exc)})") from None


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:200] or type(exc).__name__


def _check_layout(f: h5py.File, where: str) -> dict:
    """Shallow check (metadata only, no data read): attributes, keys, dtypes and shapes, and a format-2
    file's integrity (the attributes' digest, a checksum on every dataset). Returns the attrs, without the
    integrity attributes. A damaged file's metadata is an InputError naming it, whatever h5py raised."""
    try:
        return _layout(f, where)
    except InputError:
        raise
    except _H5_ERRORS as exc:
        raise InputError(f"{where}: corrupt episode file (HDF5 metadata: {_one_line(exc)})") from None


def file_format(f: h5py.File) -> int:
    """The episode file format of an open file: 2 (checksummed) or 1 (no `file_format` attribute)."""
    return int(S.normalize_attr(ATTR_FILE_FORMAT, f.attrs.get(ATTR_FILE_FORMAT, 1)))


def _layout(f: h5py.File, where: str) -> dict:
    raw = dict(f.attrs)
    integrity = {k: raw.pop(k) for k in INTEGRITY_ATTRS if k in raw}
    if integrity:
        fmt = S.normalize_attr(ATTR_FILE_FORMAT, integrity.get(ATTR_FILE_FORMAT))
        if isinstance(fmt, int) and fmt > FILE_FORMAT:
            raise InputError(f"{where}: file format {fmt}, this kinefuse reads formats 1-{FILE_FORMAT}")
        want = S.normalize_attr(ATTR_ATTRS_SHA256, integrity.get(ATTR_ATTRS_SHA256))
        if fmt != FILE_FORMAT or not isinstance(want, str):
            raise InputError(f"{where}: damaged integrity attributes ({', '.join(sorted(integrity))})")
        if attrs_digest({**raw, ATTR_FILE_FORMAT: fmt}) != want:
            raise InputError(f"{where}: attributes differ from their checksum (modified or corrupt file)")
    attrs = S.validate_attrs(raw, where)
    dims: dict[str, int] = {}
    for key, spec in S.ARRAY_SPECS.items():
        if key not in f:
            raise InputError(f"{where}: array {key!r} is missing")
        ds = f[key]
        if not isinstance(ds, h5py.Dataset) or ds.dtype != spec.dtype or len(ds.shape) != len(spec.shape):
            raise InputError(f"{where}: array {key!r} is not a {spec.dtype} dataset of shape {spec.shape}")
        for sym, n in zip(spec.shape, ds.shape, strict=True):
            if (isinstance(sym, int) and n != sym) or (isinstance(sym, str) and dims.setdefault(sym, n) != n):
                raise InputError(
                    f"{where}: array {key!r} has shape {ds.shape}, inconsistent with {spec.shape}"
                )
        if integrity:
            if not ds.fletcher32 or ds.chunks is None:
                raise InputError(
                    f"{where}: array {key!r} has no checksum (file format {FILE_FORMAT} has one)"
                )
            # a chunk the index lost reads as zeros (the fill value), which no checksum can see
            n = int(np.prod([-(-d // c) for d, c in zip(ds.shape, ds.chunks, strict=True)]))
            if ds.id.get_num_chunks() != n:
                raise InputError(f"{where}: array {key!r} has {ds.id.get_num_chunks()} of its {n} chunks")
    return attrs


def read_episode(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict]:
    """Read and fully validate one episode file; returns (arrays, attrs) with every key of the schema.

    Loads the whole episode into memory (about 2.4 MB per 640x480 frame); `EpisodeReader` reads frames.

    Raises:
        InputError: naming the file when it is missing, unreadable or does not match the schema.
    """
    path = Path(path)
    with _open_h5(path) as f:
        attrs = _check_layout(f, str(path))
        try:
            arrays = {key: f[key][()] for key in S.ARRAY_SPECS}  # a format-2 file: every checksum verified
        except _H5_ERRORS as exc:
            raise InputError(f"{path}: corrupt episode data ({_one_line(exc)})") from None
    attrs = S.validate_episode(arrays, attrs, where=str(path))
    return arrays, attrs


def verify_episode(path: str | os.PathLike) -> dict:
    """Fully validate an episode file, reading the image stacks one frame at a time; returns its attributes.

    Equivalent to `read_episode` in what it checks, with memory of about one frame.

    Raises:
        InputError: naming the file and the problem.
    """
    path = Path(path)
    with EpisodeReader(path) as r:
        where = str(path)
        small = {**r.lowdim(), S.K: r.K, S.T_CAM_PALM: r.T_cam_palm}
        dims: dict[str, int] = {}
        for key, a in small.items():
            S.validate_array(key, a, dims, where)
        S.check_force_mask(small[S.FORCE], small[S.FT_AVAILABLE], where)
        one = {**dims, "T": 1, "H": r.height, "W": r.width}
        for t in range(r.n_frames):
            for key in S.IMAGE_KEYS:
                S.validate_array(key, r._read(key, slice(t, t + 1)), dict(one), f"{where} frame {t}")
        return r.attrs


class EpisodeReader:
    """Lazy reader of one episode file: opens the file, reads frames on demand, never the whole file.

    Use as a context manager (or call `close()`). Image frames are read chunk by chunk; the small per-frame
    arrays (joint state, poses, contacts, forces, timestamps: a few hundred kB) are read whole on first use.

    Attributes:
        path: the file.
        attrs: normalised root attributes (schema.REQUIRED_ATTRS and any OPTIONAL_ATTRS present).
        file_format: 2 (every read verified by its checksum, the attributes on open) or 1 (unverified).
        n_frames: T. height, width: H, W. n_joints: J.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.file = _open_h5(self.path)
        try:
            self.attrs = _check_layout(self.file, str(self.path))
            self.file_format = file_format(self.file)
            self.n_frames, self.height, self.width = self.file[S.DEPTH].shape
            self.n_joints = self.file[S.JOINT_POS].shape[1]
        except BaseException:
            self.file.close()
            raise
        self._lowdim: dict[str, np.ndarray] | None = None

    def __enter__(self) -> EpisodeReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Close the HDF5 file (idempotent)."""
        if self.file.id.valid:
            self.file.close()

    def __len__(self) -> int:
        return self.n_frames

    def _read(self, key: str, index: Any) -> np.ndarray:
        try:
            return self.file[key][index]
        except _H5_ERRORS as exc:
            raise InputError(f"{self.path}: corrupt data in {key!r} ({_one_line(exc)})") from None

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 intrinsics, pixels."""
        return self._read(S.K, ())

    @property
    def T_cam_palm(self) -> np.ndarray:
        """(4, 4) float64 palm pose in the camera frame, metres."""
        return self._read(S.T_CAM_PALM, ())

    def lowdim(self) -> dict[str, np.ndarray]:
        """The small per-frame arrays (schema.LOWDIM_KEYS), each (T, ...), read once and cached."""
        if self._lowdim is None:
            self._lowdim = {k: self._read(k, ()) for k in S.LOWDIM_KEYS}
        return self._lowdim

    def image(self, key: str, t: int) -> np.ndarray:
        """One frame of an image stack: rgb (H, W, 3) uint8, depth (H, W) float32 m, or mask (H, W) uint8."""
        if key not in S.IMAGE_KEYS:
            raise InputError(f"{self.path}: {key!r} is not an image key ({', '.join(S.IMAGE_KEYS)})")
        return self._read(key, self._frame_index(t))

    def _frame_index(self, t: int) -> int:
        t = int(t)
        if not -self.n_frames <= t < self.n_frames:
            raise InputError(f"{self.path}: frame {t} out of range (episode has {self.n_frames} frames)")
        return t % self.n_frames

    def frame(self, t: int) -> dict[str, np.ndarray]:
        """Every per-frame array at frame t (rgb, depth, mask and the rows of the low-dim arrays)."""
        t = self._frame_index(t)
        out = {k: self._read(k, t) for k in S.IMAGE_KEYS}
        out.update({k: v[t] for k, v in self.lowdim().items()})
        return out

    def __getitem__(self, t: int) -> dict[str, np.ndarray]:
        return self.frame(t)


# ---- manifest ----------------------------------------------------------------------------------------------
def episode_record(path: Path, attrs: dict, n_frames: int, sha256: str) -> dict:
    """The manifest entry of one episode file (path relative to the dataset folder)."""
    return {
        "file": path.name,
        "episode_id": attrs.get(S.ATTR_EPISODE_ID, path.stem),
        "split": attrs.get(S.ATTR_SPLIT, "train"),
        "index": attrs.get(S.ATTR_EPISODE_INDEX),
        "seed": attrs[S.ATTR_SEED],
        "object": attrs[S.ATTR_OBJECT_NAME],
        "occluded": S.is_occluded(attrs),
        "frames": int(n_frames),
        "dropped": int(attrs[S.ATTR_DROPPED]),
        "bytes": path.stat().st_size,
        "sha256": sha256,
    }


def _counts(records: list[dict]) -> dict:
    def count(rs: list[dict]) -> dict:
        return {
            "episodes": len(rs),
            "frames": sum(r["frames"] for r in rs),
            "clean_episodes": sum(not r["occluded"] for r in rs),
            "occluded_episodes": sum(r["occluded"] for r in rs),
            "clean_frames": sum(r["frames"] for r in rs if not r["occluded"]),
            "occluded_frames": sum(r["frames"] for r in rs if r["occluded"]),
            "dropped_episodes": sum(r["dropped"] for r in rs),
            "bytes": sum(r["bytes"] for r in rs),
        }

    out = count(records)
    out["by_split"] = {s: count([r for r in records if r["split"] == s]) for s in S.SPLITS}
    return out


def build_manifest(
    records: list[dict],
    generate_args: dict | None = None,
    complete: bool = True,
    hand: dict | None = None,
    tools: dict | None = None,
) -> dict:
    """Assemble a manifest from episode records (see `episode_record`), sorted by split then index; `hand` is
    the hand's record (`kinefuse.hand.hand_record`: signature and source), stored under "hand" when given;
    `tools` the tools' records by name (`kinefuse.objects.tool_record`), stored under "tools" when given."""
    order = {s: i for i, s in enumerate(S.SPLITS)}
    records = sorted(
        records, key=lambda r: (order[r["split"]], r["index"] if r["index"] is not None else -1, r["file"])
    )
    seen: dict[int, str] = {}
    for r in records:
        if r["seed"] in seen:
            raise InputError(f"manifest: episodes {seen[r['seed']]} and {r['file']} share seed {r['seed']}")
        seen[r["seed"]] = r["file"]
    manifest = {
        "format": MANIFEST_FORMAT,
        "schema_version": S.SCHEMA_VERSION,
        "generator_version": S.GENERATOR_VERSION,
        "complete": bool(complete),
        "generate_args": generate_args,
        "counts": _counts(records),
        "seeds": {s: [r["seed"] for r in records if r["split"] == s] for s in S.SPLITS},
        "episodes": records,
    }
    if hand is not None:
        manifest["hand"] = hand
    if tools is not None:
        manifest["tools"] = tools
    return manifest


def dataset_tool_record(root: str | os.PathLike, name: str | None = None):
    """The record of a dataset's tool `name` (its manifest's "tools"), or the bare built-in name for a
    manifest from before tool records. name=None: the dataset's one tool.

    Raises:
        InputError: no manifest, several tools and no name, or a name the dataset does not hold.
    """
    from kinefuse.objects import is_mesh_spec, spec_record

    root = Path(root)
    manifest = read_manifest(root)
    names = sorted({e["object"] for e in manifest.get("episodes", [])})
    if name is None:
        if len(names) != 1:
            raise InputError(
                f"{root}: its episodes hold {len(names)} tools ({', '.join(names) or 'none'}); one is needed"
            )
        name = names[0]
    tools = manifest.get("tools")
    if isinstance(tools, dict):
        if name not in tools:
            raise InputError(f"{root / MANIFEST_NAME}: no tool {name!r} (it has {', '.join(sorted(tools))})")
        return tools[name]
    # no records (a manifest from before them, or rebuilt by `kinefuse data index`): an episode's sim config
    for e in manifest.get("episodes", []):
        if e["object"] == name and (root / e["file"]).is_file():
            with EpisodeReader(root / e["file"]) as r:
                attrs = dict(r.attrs)
            sim = _sim_config(attrs)
            if is_mesh_spec(str(sim.get("tool", ""))):
                return spec_record(
                    str(sim["tool"]), float(sim.get("tool_scale", 1.0)), sim.get("tool_symmetry")
                )
            break
    return name


def dataset_tool(root: str | os.PathLike, name: str | None = None):
    """The Tool of a dataset (`dataset_tool_record`), loaded and checked against its recorded digest
    (`kinefuse.objects.tool_from_record`)."""
    from kinefuse.objects import tool_from_record

    return tool_from_record(dataset_tool_record(root, name), str(Path(root) / MANIFEST_NAME))


def episode_tool_record(path: str | os.PathLike, attrs: dict):
    """The tool record of an episode file: its dataset manifest's (the folder it is in), else one made from
    its sim config's tool spec (`kinefuse.objects.spec_record`), else the bare built-in name."""
    from kinefuse.objects import is_mesh_spec, spec_record

    name = str(attrs[S.ATTR_OBJECT_NAME])
    root = Path(path).parent
    if (root / MANIFEST_NAME).is_file():
        with contextlib.suppress(InputError):
            tools = read_manifest(root).get("tools")
            if isinstance(tools, dict) and name in tools:
                return tools[name]
    sim = _sim_config(attrs)
    if is_mesh_spec(str(sim.get("tool", ""))):
        return spec_record(str(sim["tool"]), float(sim.get("tool_scale", 1.0)), sim.get("tool_symmetry"))
    return name


def _sim_config(attrs: dict) -> dict:
    try:
        sim = json.loads(attrs.get(S.ATTR_SIM_CONFIG) or "{}")
    except (TypeError, json.JSONDecodeError):
        sim = {}
    return sim if isinstance(sim, dict) else {}


def episode_tool(attrs: dict):
    """The Tool an episode file was simulated with, from its attributes: the tool spec of its sim config
    (a built-in name, or a mesh file with its scale and symmetry), else the built-in named by object_name."""
    from kinefuse.objects import resolve_tool

    sim = _sim_config(attrs)
    spec = sim.get("tool")
    if not spec:
        return resolve_tool(str(attrs[S.ATTR_OBJECT_NAME]))
    return resolve_tool(str(spec), float(sim.get("tool_scale", 1.0)), sim.get("tool_symmetry"))


def dataset_hand(root: str | os.PathLike):
    """The HandSpec a dataset was generated with: its manifest's "hand" record loaded and checked against the
    recorded signature (`kinefuse.hand.hand_from_record`); our hand for a manifest from before hand records.

    Raises:
        InputError: no manifest, the hand's URDF is gone, or it no longer has the recorded signature.
    """
    from kinefuse.hand import hand_from_record

    root = Path(root)
    manifest = read_manifest(root)
    return hand_from_record(manifest.get("hand"), str(root / MANIFEST_NAME))


def episode_hand(path: str | os.PathLike, attrs: dict | None = None, check_urdf: bool = True):
    """The HandSpec an episode file was simulated with: its dataset manifest's hand (the folder it is in,
    `dataset_hand`), else the hand of its sim config (hand_urdf, hand_sensing, hand_palm, package_path), else
    ours; with `check_urdf`, checked against the file's `hand_urdf_sha256` (False where only the joint names
    are needed, e.g. an export).

    Raises:
        InputError: the hand's URDF is gone or is no longer the one the episode was simulated with.
    """
    from kinefuse.hand import hand_signature, load_hand

    path = Path(path)
    if attrs is None:
        with EpisodeReader(path) as r:
            attrs = r.attrs
    root = path.parent
    hand = None
    if (root / MANIFEST_NAME).is_file():
        with contextlib.suppress(InputError):
            if isinstance(read_manifest(root).get("hand"), dict):
                hand = dataset_hand(root)
    if hand is None:
        sim = _sim_config(attrs)
        urdf = sim.get("hand_urdf")
        if urdf is None:
            hand = load_hand()
        else:
            if not Path(urdf).is_file():
                raise InputError(f"{path}: the hand's URDF {urdf} (its sim config) no longer exists")
            pkg = list(sim.get("package_path") or ()) or None
            hand = load_hand(urdf, sim.get("hand_sensing"), palm=sim.get("hand_palm"), package_path=pkg)
    want = attrs.get(S.ATTR_HAND_URDF_SHA256)
    if check_urdf and want and hand_signature(hand)["urdf_sha256"] != want:
        raise InputError(
            f"{path}: simulated with a hand URDF of sha256 {str(want)[:12]}..., not {hand.urdf_path} "
            f"(the hand its dataset or sim config names)"
        )
    return hand


def episodes_hand(episodes: Iterable[dict]):
    """The one HandSpec of manifest records (dicts with `path`): `episode_hand` of each dataset folder.

    Raises:
        InputError: no episodes, or folders of different hands (one line naming both).
    """
    from kinefuse.hand import hand_signature, signature_difference

    hands: dict[Path, Any] = {}
    for e in episodes:
        root = Path(e["path"]).parent
        if root not in hands:
            hands[root] = episode_hand(e["path"])
    if not hands:
        raise InputError("episodes: none given, so no hand")
    (r0, h0), *rest = hands.items()
    for root, h in rest:
        diff = signature_difference(hand_signature(h0), hand_signature(h))
        if diff is not None:
            raise InputError(f"episodes of {r0} and {root} are of different hands: {diff}")
    return h0


def list_episode_files(root: str | os.PathLike) -> list[Path]:
    """The episode files of a dataset folder, sorted by name (temporary files excluded)."""
    root = Path(root)
    return sorted(p for p in root.glob(f"*{S.FILE_SUFFIX}") if p.is_file() and not is_temp_file(p))


def scan_episode(path: Path) -> dict:
    """Open one episode (metadata only), hash it, and return its manifest record."""
    with EpisodeReader(path) as r:
        attrs, n = r.attrs, r.n_frames
    try:
        digest = file_sha256(path)
    except OSError as exc:
        raise InputError(f"{path}: cannot read the episode file ({exc.strerror})") from None
    return episode_record(path, attrs, n, digest)


def write_manifest(
    root: str | os.PathLike,
    generate_args: dict | None = None,
    records: list[dict] | None = None,
    complete: bool = True,
    hand: dict | None = None,
    tools: dict | None = None,
) -> dict:
    """Write `root/manifest.json` atomically and return it.

    Args:
        root: the dataset folder.
        generate_args: the arguments that made the dataset (kept from an existing manifest when None).
        records: episode records; None scans every `*.h5` file of the folder (reads metadata, hashes bytes).
        complete: False while `kinefuse generate` is still running (the manifest then doubles as its journal).
        hand: the hand's record (kept from an existing manifest when None, like generate_args).
        tools: the tools' records by name (kept from an existing manifest when None).
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: no such dataset folder")
    if records is None:
        records = [scan_episode(p) for p in list_episode_files(root)]
    if (generate_args is None or hand is None or tools is None) and (root / MANIFEST_NAME).is_file():
        with contextlib.suppress(InputError):
            old = read_manifest(root)
            generate_args = old.get("generate_args") if generate_args is None else generate_args
            hand = old.get("hand") if hand is None else hand
            tools = old.get("tools") if tools is None else tools
    manifest = build_manifest(records, generate_args, complete, hand, tools)
    try:
        atomic_write_json(root / MANIFEST_NAME, manifest)
    except OSError as exc:  # a read-only dataset, a full disk
        raise InputError(f"{root}: cannot write {MANIFEST_NAME} ({exc.strerror or exc})") from None
    return manifest


def read_manifest(root: str | os.PathLike) -> dict:
    """Read `root/manifest.json` (or a manifest path) and check its structure.

    Raises:
        InputError: naming the file when it is missing, not JSON, of another format or schema version.
    """
    root = Path(root)
    path = root if root.suffix == ".json" else root / MANIFEST_NAME
    if not path.is_file():
        raise InputError(f"{path}: no manifest (is {path.parent} a kinefuse dataset folder?)")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: unreadable manifest ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != MANIFEST_FORMAT:
        raise InputError(f"{path}: not a kinefuse dataset manifest")
    if manifest.get("schema_version") != S.SCHEMA_VERSION:
        raise InputError(
            f"{path}: schema_version {manifest.get('schema_version')}, this kinefuse reads {S.SCHEMA_VERSION}"
        )
    episodes = manifest.get("episodes")
    keys = ("file", "split", "seed", "object", "occluded", "frames", "sha256", "bytes")
    if not isinstance(episodes, list) or not all(
        isinstance(e, dict) and all(k in e for k in keys) for e in episodes
    ):
        raise InputError(f"{path}: malformed 'episodes' list")
    for e in episodes:
        if e["split"] not in S.SPLITS or Path(e["file"]).name != e["file"]:
            raise InputError(f"{path}: malformed episode entry {e['file']!r}")
    return manifest


def check_episode_files(root: str | os.PathLike, entries: Iterable[dict], checksums: bool = True) -> None:
    """Check that each manifest entry's file exists with the recorded size and (when `checksums`) sha256.

    This is what `FrameDataset` runs on the episodes it serves: a flipped byte anywhere in a file (image data
    included) changes its sha256; about 1 s per GB read (docs/dataset.md).

    Raises:
        InputError: naming the first file that does not match.
    """
    root = Path(root)
    for e in entries:
        p = root / e["file"]
        if not p.is_file():
            raise InputError(f"{p}: listed in the manifest but missing")
        if p.stat().st_size != e["bytes"]:
            raise InputError(f"{p}: size {p.stat().st_size} B differs from the manifest ({e['bytes']} B)")
        try:
            digest = file_sha256(p) if checksums else None
        except OSError as exc:
            raise InputError(f"{p}: cannot read the episode file ({exc.strerror})") from None
        if checksums and digest != e["sha256"]:
            raise InputError(
                f"{p}: sha256 differs from the manifest (modified or corrupt file; `kinefuse data check` "
                "names every problem, `kinefuse data index` accepts a deliberate change)"
            )


def check_manifest(root: str | os.PathLike, checksums: bool = True) -> dict:
    """Check that a dataset folder matches its manifest; return the manifest.

    Checks that the manifest is complete, that every listed file exists with the recorded size and (when
    `checksums`) sha256, that no episode file is unlisted, and that the counts add up.

    Raises:
        InputError: naming the first file that does not match.
    """
    root = Path(root)
    manifest = read_manifest(root)
    where = root / MANIFEST_NAME
    if not manifest.get("complete", False):
        raise InputError(f"{where}: incomplete dataset (generation was interrupted; rerun it with --resume)")
    listed = {e["file"] for e in manifest["episodes"]}
    check_episode_files(root, manifest["episodes"], checksums)
    for p in list_episode_files(root):
        if p.name not in listed:
            raise InputError(f"{p}: episode file not listed in the manifest")
    if _counts(manifest["episodes"]) != manifest.get("counts"):
        raise InputError(f"{where}: counts do not match the episode list")
    return manifest
