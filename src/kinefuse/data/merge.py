"""Merge dataset folders into one, so that a single training run sees several kinds of data (docs/dataset.md).

    kinefuse data merge data/hard data/d120 --out data/hard+d120

Each source's episode files enter the new folder under a prefix (the source folder's name, or `--prefix`):
`hard-train_00003.h5`, with the episode id `hard-train_00003` in the merged manifest, so that episodes of the
same name in two sources stay apart. The files are hard links where the file system allows it (no copy, no
extra disk) and byte copies otherwise; either way they are the sources' bytes, so the recorded sha256 of each
still holds, and `FrameDataset` verifies them as it would in the source.

Refused (`InputError`, one line naming the source): a source without a complete manifest, sources simulated
with different hands (the hand signature) or at different image sizes, a tool name recorded differently in
two sources, two episodes with the same seed (the manifest's rule), a prefix used twice, or an `--out`
folder that is not empty. Splits are kept as they are: the merged train split is the union of the sources'
train splits, and so on. `kinefuse data index` rebuilds a manifest from the files' own ids, without the
prefixes: merge again instead.

The merged manifest's "generate_args" is `{"merged": [{"source", "prefix", "generate_args"}, ...]}`, so
`kinefuse data stats` tells where each part came from.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from kinefuse.data import io
from kinefuse.errors import InputError
from kinefuse.fileio import check_output_dir


def _source(root: Path) -> dict:
    manifest = io.read_manifest(root)
    if not manifest.get("complete", False):
        raise InputError(f"{root}: its manifest is not complete (is `kinefuse generate` still running?)")
    io.check_episode_files(root, manifest["episodes"], checksums=False)
    return manifest


def _hand(sources: list[tuple[Path, dict]]):
    from kinefuse.hand import record_signature, signature_difference

    (root0, m0), *rest = sources
    sig0 = record_signature(m0.get("hand"))
    for root, m in rest:
        why = signature_difference(sig0, record_signature(m.get("hand")))
        if why is not None:
            raise InputError(f"{root}: simulated with another hand than {root0} ({why})")
    return m0.get("hand")


def _image_size(sources: list[tuple[Path, dict]]) -> None:
    """The trainer's frame cache and batches hold one image size: sources of different sizes are refused."""
    from kinefuse import schema as S

    sizes = []
    for root, m in sources:
        if not m["episodes"]:
            raise InputError(f"{root}: its manifest lists no episodes")
        with io.EpisodeReader(root / m["episodes"][0]["file"]) as r:
            sizes.append(tuple(r.image(S.RGB, 0).shape[:2]))
    for (root, _), size in zip(sources[1:], sizes[1:], strict=True):
        if size != sizes[0]:
            raise InputError(
                f"{root}: images of {size[1]}x{size[0]} px, {sources[0][0]} has {sizes[0][1]}x{sizes[0][0]}"
            )


def _tools(sources: list[tuple[Path, dict]]) -> dict | None:
    merged: dict = {}
    seen_in: dict[str, Path] = {}
    for root, m in sources:
        tools = m.get("tools")
        if not isinstance(tools, dict):
            continue
        for name, record in tools.items():
            if name in merged and merged[name] != record:
                raise InputError(
                    f"{root}: its tool {name!r} differs from the tool of that name in {seen_in[name]}"
                )
            merged[name], seen_in[name] = record, root
    return merged or None


def _place(src: Path, dst: Path) -> None:
    try:
        os.link(src, dst)
    except OSError:  # another file system, or links not allowed
        shutil.copyfile(src, dst)


def merge_datasets(
    sources: list[str | os.PathLike], out: str | os.PathLike, prefixes: list[str] | None = None
) -> dict:
    """Merge the dataset folders `sources` into the new folder `out`; return its manifest (module docstring).

    Args:
        sources: two or more dataset folders with complete manifests.
        out: the merged folder: new, or an empty folder.
        prefixes: one per source (letters, digits, '-', '_', '.'); default each source folder's name.
    """
    roots = [Path(s) for s in sources]
    if len(roots) < 2:
        raise InputError("data merge: give two or more dataset folders")
    prefixes = [r.resolve().name for r in roots] if prefixes is None else list(prefixes)
    if len(prefixes) != len(roots):
        raise InputError(f"--prefix: {len(prefixes)} prefixes for {len(roots)} datasets")
    for p in prefixes:
        if not p or not all(c.isalnum() or c in "-_." for c in p):
            raise InputError(f"--prefix {p!r}: use letters, digits, '-', '_' or '.'")
    if len(set(prefixes)) != len(prefixes):
        raise InputError(f"--prefix: {', '.join(prefixes)}: each source needs its own prefix (give --prefix)")
    out = check_output_dir(out)
    if out.exists() and any(out.iterdir()):
        raise InputError(f"--out {out}: not empty")
    loaded = [(r, _source(r)) for r in roots]
    hand, tools = _hand(loaded), _tools(loaded)
    _image_size(loaded)
    places, parts = [], []  # (source file, merged record)
    for (root, m), prefix in zip(loaded, prefixes, strict=True):
        for e in m["episodes"]:
            eid = e.get("episode_id", Path(e["file"]).stem)
            places.append(
                (root / e["file"], {**e, "file": f"{prefix}-{e['file']}", "episode_id": f"{prefix}-{eid}"})
            )
        parts.append({"source": str(root), "prefix": prefix, "generate_args": m.get("generate_args")})
    records, args = [r for _, r in places], {"merged": parts}
    io.build_manifest(records, args, True, hand, tools)  # refuses shared seeds before any file is placed
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    placed: list[Path] = []
    try:
        for src, rec in places:
            placed.append(out / rec["file"])
            _place(src, placed[-1])
        return io.write_manifest(out, args, records, complete=True, hand=hand, tools=tools)
    except BaseException as exc:  # leave no half-merged folder behind
        for path in placed:
            path.unlink(missing_ok=True)
        if created:
            shutil.rmtree(out, ignore_errors=True)
        if isinstance(exc, OSError):
            raise InputError(f"--out {out}: cannot place {placed[-1].name} ({exc.strerror or exc})") from None
        raise
