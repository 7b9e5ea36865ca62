"""`generate`: simulate episodes in parallel and write a dataset folder (episode files + manifest.json).

Seeds: episode i of split s gets the simulator seed `episode_seed(seed, s, i)`, drawn from
`numpy.random.SeedSequence(seed, spawn_key=(stream(s), i))` with a separate stream per split (train 0, val 1,
test 2). A test episode therefore never shares a seed, nor a random stream, with a training one, and the
result does not depend on the number of workers or the order episodes finish in: the same arguments give
bitwise the same arrays and attributes (not always the same file bytes: h5py's LZF filter leaves its hash
table uninitialised, so the compressed bytes, and the files' sizes and sha256, can vary from run to run).

Workers are fresh processes (multiprocessing "spawn"), so each creates its own GL context (EGL or OSMesa, from
MUJOCO_GL, which is passed through). Episodes are written atomically (kinefuse.data.io); the manifest is
rewritten after every finished episode with `"complete": false`, and it doubles as the journal of `resume`,
which keeps every episode whose file matches its recorded checksum (or, lacking one, fully validates with the
expected seed) and redoes the others. `shard=(k, n)` makes this process do only episodes j with j % n == k of
the global plan, for spreading one dataset over machines (docs/dataset.md, "Sharding").
"""

from __future__ import annotations

import dataclasses
import errno
import json
import multiprocessing as mp
import os
import resource
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from kinefuse import fileio
from kinefuse import schema as S
from kinefuse.data import io
from kinefuse.errors import InputError

SPLIT_STREAMS = {"train": 0, "val": 1, "test": 2}
DEFAULT_DROP_RETRIES = 2  # an episode that drops the tool is simulated again with up to this many new seeds
OCCLUDER_CHOICES = ("none", "physical", "mixed", "windows", "mixed-windows")
# what the occluded episodes of a mixed mode are (the others are clean)
MIXED_OCCLUDED = {"mixed": "physical", "mixed-windows": "windows"}
# Bytes per pixel and frame assumed by the free-space check: raw rgb 3 + depth 4 + mask 1 = 8 B/px; LZF on
# simulated 640x480 frames measured 2.25 B/px (docs/benchmarks.md, "## generate"); this leaves a 1.8x margin.
EST_BYTES_PER_PIXEL = 4.0
DISK_MARGIN_BYTES = 64 << 20


def episode_seed(seed: int, split: str, index: int) -> int:
    """Simulator seed (int in [0, 2**63)) of episode `index` of `split`, for the dataset seed `seed`."""
    ss = np.random.SeedSequence(entropy=int(seed), spawn_key=(SPLIT_STREAMS[split], int(index)))
    lo, hi = ss.generate_state(2, np.uint32)
    return int((int(hi) << 32 | int(lo)) >> 1)


def retry_seed(episode_seed_: int, attempt: int) -> int:
    """Simulator seed of retry `attempt` (>= 1) of an episode whose first draw dropped the tool; attempt 0 is
    the episode seed itself. Drawn from `SeedSequence(episode_seed, spawn_key=(attempt,))`."""
    if attempt == 0:
        return int(episode_seed_)
    ss = np.random.SeedSequence(entropy=int(episode_seed_), spawn_key=(int(attempt),))
    lo, hi = ss.generate_state(2, np.uint32)
    return int((int(hi) << 32 | int(lo)) >> 1)


def is_occluded_index(index: int, fraction: float) -> bool:
    """For "mixed" and "mixed-windows": whether episode `index` of a split is occluded; spreads
    round(n * fraction) evenly."""
    return int(np.floor((index + 1) * fraction + 1e-9)) > int(np.floor(index * fraction + 1e-9))


@dataclass(frozen=True)
class GenerateConfig:
    """Arguments of one `kinefuse generate` run.

    Attributes:
        out: dataset folder.
        episodes: training episodes (>= 1). val_episodes, test_episodes: episodes of those splits (>= 0).
        frames: frames per episode T (>= 1).
        occluders: "none" (clean), "physical" (occluder primitives), "mixed" (`occluded_fraction` of each
            split's episodes physical, spread evenly, the others clean), "windows" (hidden windows: a moving
            occluder hides most of the tool 1-2 times per episode, `kinefuse.sim.occluders`) or
            "mixed-windows" (`occluded_fraction` of each split's episodes "windows", the others clean).
        objects: tools, used in turn (episode i of a split gets objects[i % len(objects)]): built-in names,
            procedural variants "variant:N" (`kinefuse.objects.variants`) or mesh files (.obj, .stl, .ply,
            .glb, .gltf; stored as absolute paths). tool_scale: the mesh files' units in metres;
            tool_symmetry: their symmetry ("none" or "axis"; None = "none"). Every tool is loaded and
            units-checked here (`kinefuse.objects.resolve_tool`); names (from a mesh's file name,
            `kinefuse.objects.mesh_file.default_tool_name`) must differ.
        seed: dataset seed (>= 0); see `episode_seed`.
        workers: processes (>= 1).
        resume: continue an interrupted or partial run in `out`.
        width, height: image size, px. fps: camera rate, Hz. motion: motion source. render_scale: see
            kinefuse.sim.EpisodeConfig. depth_noise: apply the depth sensor model. hand_urdf: None = our hand.
        hand_sensing, hand_palm, package_path: the hand's sensing file, palm link and `package://` search
            folders (`kinefuse.hand.load_hand`).
        drop_retries: an episode that drops the tool is simulated again with the next seed draw
            (`retry_seed`) up to this many times; the longest attempt is kept, flagged `dropped`, when all do.
        shard: (k, n): do only the episodes j (global plan order) with j % n == k.
    """

    out: str
    episodes: int
    frames: int
    occluders: str = "none"
    objects: tuple[str, ...] = ("pencil",)
    seed: int = 0
    workers: int = 1
    resume: bool = False
    width: int = 640
    height: int = 480
    fps: float = 30.0
    motion: str = "guided"
    render_scale: float = 1.0
    depth_noise: bool = True
    hand_urdf: str | None = None
    val_episodes: int = 0
    test_episodes: int = 0
    occluded_fraction: float = 1.0 / 3.0
    shard: tuple[int, int] = (0, 1)
    hand_sensing: str | None = None
    hand_palm: str | None = None
    package_path: tuple[str, ...] = ()
    drop_retries: int = DEFAULT_DROP_RETRIES
    tool_scale: float = 1.0
    tool_symmetry: str | None = None

    def __post_init__(self) -> None:
        def posint(name: str, minimum: int) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < minimum:
                raise InputError(f"--{name.replace('_', '-')}: must be an integer >= {minimum}, got {v!r}")

        for name in ("episodes", "frames", "workers", "width", "height"):
            posint(name, 1)
        for name in ("seed", "val_episodes", "test_episodes", "drop_retries"):
            posint(name, 0)
        if self.occluders not in OCCLUDER_CHOICES:
            raise InputError(f"--occluders: {self.occluders!r} is not one of {', '.join(OCCLUDER_CHOICES)}")
        if not 0.0 < self.occluded_fraction <= 1.0:
            raise InputError(f"--occluded-fraction: must be in (0, 1], got {self.occluded_fraction}")
        if not self.objects:
            raise InputError("--objects: no tool name given")
        from kinefuse.objects import check_tool_spec, is_builtin_name, is_mesh_spec, resolve_tool
        from kinefuse.objects.record import check_scale

        object.__setattr__(self, "objects", tuple(check_tool_spec(o) for o in self.objects))
        object.__setattr__(self, "tool_scale", check_scale(self.tool_scale))
        meshes = [o for o in self.objects if is_mesh_spec(o)]
        if not meshes and (self.tool_scale != 1.0 or self.tool_symmetry is not None):
            raise InputError("--tool-scale / --tool-symmetry: apply to mesh files in --objects, none given")
        names: dict[str, str] = {}
        for spec in dict.fromkeys(self.objects):
            tool = resolve_tool(spec, *self.tool_options(spec))
            if is_mesh_spec(spec) and is_builtin_name(tool.name):
                raise InputError(
                    f"--objects {spec}: its tool name {tool.name!r} (from the file's name) is a built-in "
                    "tool's; rename the mesh file"
                )
            if tool.name in names:
                raise InputError(
                    f"--objects {spec}: its tool name {tool.name!r} is also that of {names[tool.name]}; "
                    "rename the mesh file"
                )
            names[tool.name] = spec
        k, n = self.shard
        if not (isinstance(k, int) and isinstance(n, int) and n >= 1 and 0 <= k < n):
            raise InputError(f"--shard: must be k/n with 0 <= k < n, got {k}/{n}")
        if self.hand_urdf is not None and not Path(self.hand_urdf).is_file():
            raise InputError(f"--hand-urdf: no such file {self.hand_urdf!r}")
        if self.hand_sensing is not None and not Path(self.hand_sensing).is_file():
            raise InputError(f"--hand-sensing: no such file {self.hand_sensing!r}")
        if (self.hand_sensing is not None or self.hand_palm is not None) and self.hand_urdf is None:
            raise InputError("--hand-sensing / --palm: need --hand-urdf")
        object.__setattr__(self, "package_path", tuple(str(p) for p in self.package_path))

    def generate_args(self) -> dict:
        """What determines the episodes (stored in the manifest; `resume` must match it)."""
        d = dataclasses.asdict(self)
        for k in ("out", "workers", "resume"):
            d.pop(k)
        d["objects"] = list(self.objects)
        d["shard"] = f"{self.shard[0]}/{self.shard[1]}"
        # the hand options appear only when given, so a dataset of our hand keeps its arguments (and resumes)
        for k in ("hand_sensing", "hand_palm", "package_path"):
            if not d[k]:
                d.pop(k)
        if "package_path" in d:
            d["package_path"] = list(d["package_path"])
        if d["drop_retries"] == DEFAULT_DROP_RETRIES:  # datasets from before the grasp check still resume
            d.pop("drop_retries")
        if d["tool_scale"] == 1.0:  # the tool options appear only when given, as the hand's
            d.pop("tool_scale")
        if d["tool_symmetry"] is None:
            d.pop("tool_symmetry")
        return d

    def tool_options(self, spec: str) -> tuple[float, str | None]:
        """(scale, symmetry) of one tool of `objects`: the --tool-* options for a mesh, (1, None) for a
        built-in."""
        from kinefuse.objects import is_mesh_spec

        return (self.tool_scale, self.tool_symmetry) if is_mesh_spec(spec) else (1.0, None)

    def tool_names(self) -> dict[str, str]:
        """{spec: tool name} of `objects` (a built-in's name, a mesh's file stem)."""
        from kinefuse.objects import resolve_tool

        return {o: resolve_tool(o, *self.tool_options(o)).name for o in dict.fromkeys(self.objects)}

    def tool_records(self) -> dict[str, dict]:
        """The manifest's "tools": each tool's record (`kinefuse.objects.tool_record`) by name."""
        from kinefuse.objects import spec_record

        out = {}
        for spec in dict.fromkeys(self.objects):
            rec = spec_record(spec, *self.tool_options(spec))
            out[rec["signature"]["name"]] = rec
        return out

    def hand_options(self) -> dict:
        """The EpisodeConfig hand fields beyond hand_urdf that were given (empty for a plain URDF)."""
        out = {
            "hand_sensing": self.hand_sensing,
            "hand_palm": self.hand_palm,
            "package_path": self.package_path,
        }
        return {k: v for k, v in out.items() if v}


@dataclass(frozen=True)
class EpisodeTask:
    """One planned episode (picklable: sent to a worker)."""

    split: str
    index: int
    seed: int
    tool: str
    occluders: str  # "none" | "physical" | "windows"
    path: str
    sim_config: dict = field(default_factory=dict)
    drop_retries: int = 0

    @property
    def episode_id(self) -> str:
        return f"{self.split}_{self.index:05d}"


def plan_episodes(cfg: GenerateConfig) -> list[EpisodeTask]:
    """Every episode of the dataset (all shards), in order train, val, test."""
    out = Path(cfg.out)
    names = cfg.tool_names()
    tasks = []
    for split, n in (("train", cfg.episodes), ("val", cfg.val_episodes), ("test", cfg.test_episodes)):
        for i in range(n):
            if cfg.occluders in MIXED_OCCLUDED:
                occ = MIXED_OCCLUDED[cfg.occluders] if is_occluded_index(i, cfg.occluded_fraction) else "none"
            else:
                occ = cfg.occluders
            spec = cfg.objects[i % len(cfg.objects)]
            scale, symmetry = cfg.tool_options(spec)
            # a mesh's scale and symmetry only when given, so a built-in tool's episodes keep their sim config
            tool_opts = {
                k: v for k, v in (("tool_scale", scale), ("tool_symmetry", symmetry)) if v not in (1.0, None)
            }
            sim_config = dict(
                tool=spec,
                frames=cfg.frames,
                occluders=occ,
                motion=cfg.motion,
                width=cfg.width,
                height=cfg.height,
                fps=cfg.fps,
                hand_urdf=cfg.hand_urdf,
                depth_noise=cfg.depth_noise,
                render_scale=cfg.render_scale,
                **cfg.hand_options(),
                **tool_opts,
            )
            path = out / f"{split}_{i:05d}{S.FILE_SUFFIX}"
            tasks.append(
                EpisodeTask(
                    split,
                    i,
                    episode_seed(cfg.seed, split, i),
                    names[spec],
                    occ,
                    str(path),
                    sim_config,
                    cfg.drop_retries,
                )
            )
    return tasks


def estimate_bytes(cfg: GenerateConfig, n_episodes: int) -> int:
    """Disk estimate for `n_episodes` episodes (EST_BYTES_PER_PIXEL per pixel and frame, plus a margin)."""
    w, h = max(1, round(cfg.width * cfg.render_scale)), max(1, round(cfg.height * cfg.render_scale))
    return int(n_episodes * cfg.frames * w * h * EST_BYTES_PER_PIXEL) + DISK_MARGIN_BYTES


# ---- worker side -------------------------------------------------------------------------------------------
def _init_worker(env: dict[str, str]) -> None:
    os.environ.update(env)


def _hand_attrs(sim_config: dict) -> dict:
    """Hand name, URDF sha256 and the joint/finger layout, from kinefuse.hand."""
    hand = _hand(sim_config)
    return {
        S.ATTR_HAND_NAME: str(hand.name),
        S.ATTR_HAND_URDF_SHA256: fileio.file_sha256(hand.urdf_path),
        S.ATTR_JOINT_NAMES: json.dumps(list(hand.joint_names)),
        S.ATTR_FINGER_NAMES: json.dumps([f.name for f in hand.fingers]),
        S.ATTR_JOINT_FINGER: json.dumps([int(x) for x in np.asarray(hand.joint_finger)]),
    }


def _hand(sim_config: dict):
    from kinefuse.sim import EpisodeConfig
    from kinefuse.sim.episode import hand_of

    keys = ("hand_urdf", "hand_sensing", "hand_palm", "package_path")
    return hand_of(EpisodeConfig(**{k: sim_config[k] for k in keys if k in sim_config}))


def hand_record_of(cfg: GenerateConfig) -> dict:
    """The manifest's "hand" entry of a run (`kinefuse.hand.hand_record`)."""
    from kinefuse.hand import hand_record

    opts = cfg.hand_options()
    hand = _hand({"hand_urdf": cfg.hand_urdf, **opts})
    return hand_record(hand, cfg.hand_sensing, cfg.hand_palm, list(hand.package_path))


def _jsonable(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


_TIMING_ATTRS = ("sim_seconds",)


def episode_attrs(task: EpisodeTask, sim_attrs: dict, hand: dict) -> dict:
    """The file attributes of an episode from the simulator's attributes, the task and the hand."""
    sim_attrs = _jsonable(dict(sim_attrs))
    occ = sim_attrs.pop(S.ATTR_OCCLUDERS, [])
    if isinstance(occ, str):
        occ = json.loads(occ)
    if task.occluders in ("physical", "windows") and not occ:
        raise RuntimeError(
            f"episode {task.episode_id}: the simulator placed no occluder in a {task.occluders} episode"
        )
    attrs = dict(hand)
    for key in (S.ATTR_HAND_NAME, S.ATTR_HAND_URDF_SHA256):
        if isinstance(sim_attrs.get(key), str):
            attrs[key] = sim_attrs.pop(key)
    attrs.update(
        {
            S.ATTR_OBJECT_NAME: task.tool,
            S.ATTR_OCCLUDERS: json.dumps(occ),
            S.ATTR_SEED: int(task.seed),
            S.ATTR_GENERATOR_VERSION: S.GENERATOR_VERSION,
            S.ATTR_SCHEMA_VERSION: S.SCHEMA_VERSION,
            S.ATTR_FPS: float(sim_attrs.pop(S.ATTR_FPS, task.sim_config["fps"])),
            S.ATTR_DROPPED: int(bool(sim_attrs.pop(S.ATTR_DROPPED, 0))),
            S.ATTR_SPLIT: task.split,
            S.ATTR_EPISODE_ID: task.episode_id,
            S.ATTR_EPISODE_INDEX: int(task.index),
            S.ATTR_SIM_CONFIG: json.dumps(task.sim_config, sort_keys=True),
        }
    )
    # wall-clock figures differ run to run: never stored, so that the same seed gives the same content
    for key in (
        S.ATTR_SEED,
        S.ATTR_OBJECT_NAME,
        "tool",
        S.ATTR_SCHEMA_VERSION,
        S.ATTR_GENERATOR_VERSION,
        *_TIMING_ATTRS,
    ):
        sim_attrs.pop(key, None)
    attrs[S.ATTR_SIM_ATTRS] = json.dumps(sim_attrs, sort_keys=True, default=str)
    return attrs


def run_episode(task: EpisodeTask) -> dict:
    """Simulate and write one episode; returns its manifest record plus timings and the worker's peak RSS.

    The grasp check: an attempt that drops the tool is simulated again with the next seed draw
    (`retry_seed`), up to `task.drop_retries` times; the first attempt that holds it is written, else the
    longest one (flagged `dropped`). The attempts and the dropped seeds are in the episode's sim attributes.
    """
    from kinefuse.sim import EpisodeConfig, simulate_episode

    path = Path(task.path)
    t0 = time.perf_counter()
    best, dropped_seeds = None, []
    for attempt in range(task.drop_retries + 1):
        seed = retry_seed(task.seed, attempt)
        try:
            # the image stacks of the previous episode of this process are reused: it is written and dropped
            arrays, sim_attrs = simulate_episode(EpisodeConfig(**task.sim_config), seed, reuse_buffers=True)
        except InputError:
            raise
        except Exception as exc:  # name the episode: the traceback alone does not say which one failed
            raise RuntimeError(
                f"episode {task.episode_id} (seed {seed}): simulation failed: {exc!r}"
            ) from exc
        n = int(np.asarray(arrays[S.DEPTH]).shape[0])
        if best is None or n > best[2]:
            # a copy: the next attempt reuses the image stacks
            best = (
                arrays if not sim_attrs[S.ATTR_DROPPED] else {k: np.array(v) for k, v in arrays.items()},
                sim_attrs,
                n,
                seed,
            )
        if not sim_attrs[S.ATTR_DROPPED]:
            best = (arrays, sim_attrs, n, seed)
            break
        dropped_seeds.append(int(seed))
    arrays, sim_attrs, n, seed = best
    sim_attrs = dict(sim_attrs)
    if dropped_seeds:  # only where a retry happened, so an episode that held the tool keeps its attributes
        sim_attrs["grasp_attempts"] = len(dropped_seeds) + (0 if sim_attrs[S.ATTR_DROPPED] else 1)
        sim_attrs["dropped_seeds"] = dropped_seeds
    t1 = time.perf_counter()
    attrs = episode_attrs(
        dataclasses.replace(task, seed=seed), sim_attrs, _cached_hand_attrs(task.sim_config)
    )
    try:
        digest = io.write_episode(path, arrays, attrs)
    except OSError as exc:
        if exc.errno == errno.ENOSPC or "No space" in str(exc):
            raise InputError(f"--out {path.parent}: disk full while writing {path.name}") from None
        raise
    t2 = time.perf_counter()
    record = grasp_record(io.episode_record(path, S.validate_attrs(attrs), n, digest), attrs)
    return {
        "record": record,
        "sim_s": t1 - t0,
        "write_s": t2 - t1,
        "pid": os.getpid(),
        "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def grasp_record(record: dict, attrs: dict) -> dict:
    """A manifest record with the episode's grasp check: contact_share, tip_contact_share, attempts."""
    try:
        sim = json.loads(attrs.get(S.ATTR_SIM_ATTRS, "{}"))
    except (TypeError, json.JSONDecodeError):
        sim = {}
    out = dict(record)
    for key in ("contact_share", "tip_contact_share"):
        if key in sim:
            out[key] = sim[key]
    out["attempts"] = int(sim.get("grasp_attempts", 1))
    return out


def grasp_summary(records: list[dict]) -> dict:
    """Dataset-level grasp check from manifest records: dropped and retried episodes, contact shares."""
    shares = [r["contact_share"] for r in records if "contact_share" in r]
    tips = [r["tip_contact_share"] for r in records if "tip_contact_share" in r]
    return {
        "episodes": len(records),
        "dropped_episodes": sum(int(r.get("dropped", 0)) for r in records),
        "retried_episodes": sum(int(r.get("attempts", 1)) > 1 for r in records),
        "contact_share_mean": float(np.mean(shares)) if shares else None,
        "contact_share_min": float(np.min(shares)) if shares else None,
        "tip_contact_share_mean": float(np.mean(tips)) if tips else None,
        "dropped": [r["file"] for r in records if int(r.get("dropped", 0))],
    }


_HAND_CACHE: dict = {}


def _cached_hand_attrs(sim_config: dict) -> dict:
    key = json.dumps({k: v for k, v in sim_config.items() if k.startswith("hand_") or k == "package_path"})
    if key not in _HAND_CACHE:
        _HAND_CACHE[key] = _hand_attrs(sim_config)
    return _HAND_CACHE[key]


# ---- driver side -------------------------------------------------------------------------------------------
def _prepare_out(cfg: GenerateConfig) -> Path:
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {out}: cannot create the folder ({exc.strerror})") from None
    if any(out.iterdir()) and not cfg.resume:
        raise InputError(f"--out {out}: folder is not empty; use --resume to continue it, or another folder")
    try:
        with tempfile.NamedTemporaryFile(dir=out, prefix=".write-test-"):
            pass
    except OSError as exc:
        raise InputError(f"--out {out}: folder is not writable ({exc.strerror})") from None
    return out


def _check_space(cfg: GenerateConfig, out: Path, n_episodes: int) -> None:
    need = estimate_bytes(cfg, n_episodes)
    free = shutil.disk_usage(out).free
    if free < need:
        raise InputError(
            f"--out {out}: about {need / 1e9:.2f} GB needed for {n_episodes} episodes, "
            f"only {free / 1e9:.2f} GB free"
        )


def _existing_ok(task: EpisodeTask, known: dict | None) -> dict | None:
    """The manifest record of an already written episode file if it is complete and the one planned."""
    path = Path(task.path)
    if not path.is_file():
        return None
    seeds = {retry_seed(task.seed, a) for a in range(task.drop_retries + 1)}  # a retried episode's seed too
    if known is not None and known.get("seed") in seeds and known.get("bytes") == path.stat().st_size:
        if fileio.file_sha256(path) == known.get("sha256"):
            return known
    try:
        attrs = io.verify_episode(path)
        with io.EpisodeReader(path) as r:
            n = r.n_frames
    except InputError:
        return None
    if attrs[S.ATTR_SEED] not in seeds or attrs[S.ATTR_OBJECT_NAME] != task.tool:
        return None
    if attrs.get(S.ATTR_SIM_CONFIG) != json.dumps(task.sim_config, sort_keys=True):
        return None
    return grasp_record(io.episode_record(path, attrs, n, fileio.file_sha256(path)), attrs)


def generate(
    out: str | os.PathLike,
    episodes: int,
    frames: int,
    occluders: str = "none",
    objects: tuple[str, ...] | list[str] = ("pencil",),
    seed: int = 0,
    workers: int = 1,
    resume: bool = False,
    *,
    in_process: bool | None = None,
    progress: bool = True,
    **options,
) -> dict:
    """Generate (or resume) a dataset folder; return a summary with the manifest and the timings.

    Args:
        out, episodes, frames, occluders, objects, seed, workers, resume: see GenerateConfig.
        in_process: run episodes in this process (default: when workers == 1).
        progress: show a tqdm bar (stderr).
        **options: further GenerateConfig fields (width, height, fps, motion, render_scale, depth_noise,
            hand_urdf, hand_sensing, hand_palm, package_path, drop_retries, val_episodes, test_episodes,
            occluded_fraction, shard).

    Returns:
        {"manifest": the manifest (its "hand": `kinefuse.hand.hand_record`), "grasp": `grasp_summary` of all
         its episodes, "generated": episodes simulated now, "reused": episodes kept by resume,
         "frames_generated", "wall_s", "frames_per_s", "sim_s", "write_s" (summed over episodes),
         "worker_max_rss_mb": peak RSS of the process(es) that simulated}.

    Raises:
        InputError: bad arguments, a non-empty `out` without `resume`, an unwritable or too full `out`, or a
            `resume` whose arguments differ from the manifest's.
    """
    try:
        cfg = GenerateConfig(
            out=str(out),
            episodes=episodes,
            frames=frames,
            occluders=occluders,
            objects=tuple(objects),
            seed=seed,
            workers=workers,
            resume=resume,
            **options,
        )
    except TypeError as exc:
        raise InputError(f"generate: {exc}") from None
    mine = _shard_episodes(cfg)
    if resume and not Path(cfg.out).is_dir():
        raise InputError(
            f"--resume: --out {cfg.out} does not exist, so there is nothing to resume; start it without "
            "--resume"
        )
    out = _prepare_out(cfg)
    args = cfg.generate_args()
    hand = hand_record_of(cfg)
    tools = cfg.tool_records()
    known = _resumed_records(out, args, hand, tools, mine) if resume else {}
    records, todo = _reused_and_todo(mine, known, resume)
    reused = len(records)
    _check_space(cfg, out, len(todo))
    io.write_manifest(out, args, list(records.values()), complete=not todo, hand=hand, tools=tools)

    stats = {"sim_s": 0.0, "write_s": 0.0, "rss": {}}
    t_start = time.perf_counter()
    bar = tqdm(
        total=len(todo) * cfg.frames, unit="frame", desc="generate", file=sys.stderr, disable=not progress
    )

    def finish(result: dict) -> None:
        rec = result["record"]
        records[rec["file"]] = rec
        stats["sim_s"] += result["sim_s"]
        stats["write_s"] += result["write_s"]
        stats["rss"][result["pid"]] = max(stats["rss"].get(result["pid"], 0.0), result["max_rss_mb"])
        io.write_manifest(
            out, args, list(records.values()), complete=len(records) == len(mine), hand=hand, tools=tools
        )
        bar.update(cfg.frames)

    try:
        _run_episodes(cfg, todo, in_process, finish)
    finally:
        bar.close()
    wall = time.perf_counter() - t_start
    manifest = io.write_manifest(out, args, list(records.values()), complete=True, hand=hand, tools=tools)
    n_frames = sum(records[Path(t.path).name]["frames"] for t in todo)
    return {
        "manifest": manifest,
        "grasp": grasp_summary(manifest["episodes"]),
        "generated": len(todo),
        "reused": reused,
        "frames_generated": n_frames,
        "wall_s": wall,
        "frames_per_s": n_frames / wall if wall > 0 and n_frames else 0.0,
        "sim_s": stats["sim_s"],
        "write_s": stats["write_s"],
        "worker_max_rss_mb": max(stats["rss"].values(), default=0.0),
        "worker_rss_mb": sorted(stats["rss"].values()),
    }


def _shard_episodes(cfg: GenerateConfig) -> list[EpisodeTask]:
    """The planned episodes of this shard (`cfg.shard` k/n: episodes j with j % n == k)."""
    plan = plan_episodes(cfg)
    k, n = cfg.shard
    mine = [t for j, t in enumerate(plan) if j % n == k]
    if not mine:
        raise InputError(f"--shard {k}/{n}: no episodes for this shard ({len(plan)} in all)")
    return mine


def _resumed_records(out: Path, args: dict, hand: dict, tools: dict, mine: list[EpisodeTask]) -> dict:
    """--resume: drop temp files, check that `out` was generated with these arguments, this hand and these
    tools and holds nothing else; return the manifest's episode records by file name (none without one)."""
    known: dict[str, dict] = {}
    for p in out.iterdir():
        if fileio.is_temp_file(p):
            p.unlink(missing_ok=True)
    if (out / io.MANIFEST_NAME).is_file():
        old = io.read_manifest(out)
        if old.get("generate_args") != args:
            prev = old.get("generate_args") or {}
            diff = sorted(a for a in set(args) | set(prev) if args.get(a) != prev.get(a))
            raise InputError(
                f"--resume: {out} was generated with other arguments ({', '.join(diff)} differ); "
                "use the same arguments or another folder"
            )
        if isinstance(old.get("hand"), dict):
            from kinefuse.hand import record_signature, signature_difference

            diff = signature_difference(record_signature(old["hand"]), hand["signature"])
            if diff is not None:
                raise InputError(f"--resume: {out} was generated with another hand ({diff})")
        if isinstance(old.get("tools"), dict):
            from kinefuse.objects import tool_difference

            for name, rec in tools.items():
                diff = tool_difference(old["tools"].get(name, name), rec, "it was generated with")
                if diff is not None:
                    raise InputError(f"--resume: {out}: {diff}")
        known = {e["file"]: e for e in old["episodes"]}
    planned = {Path(t.path).name for t in mine} | {io.MANIFEST_NAME}
    # .cache holds derived data of the training code (kinefuse.train.cache), never episodes
    extra = sorted(p.name for p in out.iterdir() if p.name not in planned and p.name != ".cache")
    if extra:
        raise InputError(
            f"--resume: {out / extra[0]} is not part of this dataset; move it away or use another folder"
        )
    return known


def _reused_and_todo(
    mine: list[EpisodeTask], known: dict, resume: bool
) -> tuple[dict[str, dict], list[EpisodeTask]]:
    """The records of the episode files kept (complete and as planned, `resume` only) by file name, and the
    episodes to simulate (their stale files removed)."""
    records: dict[str, dict] = {}
    todo: list[EpisodeTask] = []
    for t in mine:
        rec = _existing_ok(t, known.get(Path(t.path).name)) if resume else None
        if rec is not None:
            records[rec["file"]] = rec
        else:
            Path(t.path).unlink(missing_ok=True)
            todo.append(t)
    return records, todo


def _run_episodes(cfg: GenerateConfig, todo: list[EpisodeTask], in_process: bool | None, finish) -> None:
    """Simulate `todo`, in this process (default: when workers == 1) or a spawn pool of `cfg.workers`,
    passing each episode's result to `finish` as it arrives."""
    if in_process if in_process is not None else cfg.workers == 1:
        for t in todo:
            finish(run_episode(t))
    elif todo:
        env = {
            k: v
            for k, v in os.environ.items()
            if k in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "MUJOCO_EGL_DEVICE_ID")
        }
        ctx = mp.get_context("spawn")
        with ctx.Pool(min(cfg.workers, len(todo)), initializer=_init_worker, initargs=(env,)) as pool:
            for result in pool.imap_unordered(run_episode, todo, chunksize=1):
                finish(result)
