"""Atomic file writes, output-folder checks and file hashes: the file helpers every layer may use.

Every write is atomic: the bytes go to a temporary name in the destination folder (a dot-file that no reader
lists), are fsync'ed, and the file is renamed over the destination with `os.replace`. An interrupted or killed
write therefore never leaves a file under the real name; at worst a `.NAME.tmp-*` file remains
(`is_temp_file`), which `kinefuse generate --resume` removes.

Episode files and the dataset manifest, written through these helpers, are `kinefuse.data.io`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import secrets
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from kinefuse.errors import InputError

__all__ = [
    "TMP_MARK",
    "atomic_output",
    "atomic_write_bytes",
    "atomic_write_json",
    "check_output_dir",
    "file_sha256",
    "is_temp_file",
    "temp_path_for",
]

TMP_MARK = ".tmp-"


def temp_path_for(path: Path) -> Path:
    """A unique temporary name beside `path` (same folder, so the rename is atomic); keeps the suffix."""
    return path.with_name(f".{path.name}{TMP_MARK}{os.getpid()}-{secrets.token_hex(4)}{path.suffix}")


def is_temp_file(path: Path) -> bool:
    """True for a leftover temporary file of an interrupted atomic write."""
    return path.name.startswith(".") and TMP_MARK in path.name


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path to write `path` through; on success fsync and rename it, on any error remove it.

    Example:
        with atomic_output("plot.png") as tmp:
            fig.savefig(tmp)
    """
    path = Path(path)
    tmp = temp_path_for(path)
    try:
        yield tmp
        if not tmp.exists():
            raise OSError(f"{path}: the writer produced no file")
        _fsync_path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    with contextlib.suppress(OSError):
        _fsync_path(path.parent)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write `data` to `path` atomically (temporary name, fsync, rename)."""
    with atomic_output(path) as tmp, open(tmp, "wb") as f:
        f.write(data)


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write `obj` as indented JSON to `path` atomically."""
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=False) + "\n").encode("utf-8"))


def check_output_dir(path: str | os.PathLike, flag: str = "--out") -> Path:
    """Check that `path` can be (or already is) a writable output folder; creates nothing.

    The folder itself, or its nearest existing parent when it does not exist yet, must be a folder in which a
    file can be created (probed with a temporary file, so that read-only mounts are caught too).

    Raises:
        InputError: `flag` and the path, with the problem: an existing file, a file among the parents, or a
            folder that is not writable.
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise InputError(f"{flag} {out}: exists and is not a folder")
    base = out
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir():
        raise InputError(f"{flag} {out}: {base} is a file, not a folder")
    try:
        with tempfile.NamedTemporaryFile(dir=base, prefix=".write-test-"):
            pass
    except OSError as exc:
        what = "folder" if base == out else f"parent folder {base}"
        raise InputError(f"{flag} {out}: {what} is not writable ({exc.strerror})") from None
    return out


def file_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
