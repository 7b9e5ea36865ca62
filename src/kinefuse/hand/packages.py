"""Mesh references of a URDF as makers publish them: `package://PKG/...` through the ROS package path.

The ROS convention (rospack, ament): a package is a folder with a `package.xml` whose `<name>` is the package
name. Each entry of the search path is a folder that is a package itself or that contains packages (searched
recursively, not inside packages, skipping folders with a `CATKIN_IGNORE` or `COLCON_IGNORE` file); a ROS 2
install prefix (`<prefix>/share/<PKG>`) is found the same way. Packages are looked for, in order, on the
explicit `package_path` (`--package-path`), on `ROS_PACKAGE_PATH`, and last in the folders above the URDF
(a URDF inside its own package). A folder named PKG without a `package.xml` counts as the package when no
folder declares that name.

Every failure is an `InputError` naming the URDF, the link and the reference.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from pathlib import Path

from kinefuse.errors import InputError

PACKAGE_PATH_ENV = "ROS_PACKAGE_PATH"
PACKAGE_SCHEME = "package://"
FILE_SCHEME = "file://"
_IGNORE_MARKERS = ("CATKIN_IGNORE", "COLCON_IGNORE", "AMENT_IGNORE")
_MAX_DEPTH = 6  # folder levels searched below a search-path entry


def search_path(
    package_path: str | os.PathLike | Sequence[str | os.PathLike] | None = None,
) -> tuple[Path, ...]:
    """The package search path: the explicit entries (a list, or one string with `os.pathsep`), then
    `ROS_PACKAGE_PATH`; empty entries dropped, order kept, duplicates removed."""
    entries: list[str] = []
    if package_path is not None:
        items = [package_path] if isinstance(package_path, str | os.PathLike) else list(package_path)
        for item in items:
            entries.extend(str(item).split(os.pathsep))
    entries.extend(os.environ.get(PACKAGE_PATH_ENV, "").split(os.pathsep))
    out: list[Path] = []
    for e in entries:
        if e.strip():
            p = Path(e.strip()).expanduser().resolve()
            if p not in out:
                out.append(p)
    return tuple(out)


def package_name(folder: Path) -> str | None:
    """The `<name>` in `folder/package.xml`, or None when the folder has no readable package.xml."""
    xml = folder / "package.xml"
    if not xml.is_file():
        return None
    try:
        node = ET.parse(xml).getroot().find("name")
    except (ET.ParseError, OSError):
        return None
    return None if node is None or not (node.text or "").strip() else node.text.strip()


def _walk(entry: Path) -> Iterable[Path]:
    """Folders under `entry` (entry first, breadth first), not descending into packages or ignored folders."""
    level = [entry]
    for _ in range(_MAX_DEPTH + 1):
        nxt: list[Path] = []
        for d in level:
            if any((d / m).exists() for m in _IGNORE_MARKERS):
                continue
            yield d
            if package_name(d) is not None and d != entry:
                continue
            try:
                children = sorted(c for c in d.iterdir() if c.is_dir() and not c.name.startswith("."))
            except OSError:
                continue
            nxt.extend(children)
        level = nxt
        if not level:
            break


def _find_in(entry: Path, name: str) -> Path | None:
    if not entry.is_dir():
        return None
    named = None
    for d in _walk(entry):
        pn = package_name(d)
        if pn == name:
            return d
        if named is None and pn is None and d.name == name:
            named = d
    share = entry / "share" / name  # a ROS 2 install prefix
    if share.is_dir():
        return share
    return named


def find_package(name: str, search: Sequence[Path], urdf_path: Path | None = None) -> Path | None:
    """The folder of package `name` on `search` (see the module docstring), else above `urdf_path`."""
    for entry in search:
        found = _find_in(entry, name)
        if found is not None:
            return found
    if urdf_path is not None:
        for d in Path(urdf_path).resolve().parents:
            if package_name(d) == name:
                return d
    return None


def resolve_mesh(filename: str, urdf_path: Path, link: str, search: Sequence[Path]) -> Path:
    """The file a URDF mesh reference names.

    Args:
        filename: the `<mesh filename>` as written: `package://PKG/rel`, `file:///abs`, an absolute path or
            a path relative to the URDF's folder.
        urdf_path: the URDF file.
        link: the link the mesh belongs to (for the message).
        search: the package search path (`search_path`).

    Returns:
        The existing file (absolute).

    Raises:
        InputError: unknown package or missing file, naming the URDF, the link and the reference.
    """
    where = f"{urdf_path}: link {link!r} mesh {filename!r}"
    if filename.startswith(PACKAGE_SCHEME):
        rest = filename[len(PACKAGE_SCHEME) :]
        pkg, _, rel = rest.partition("/")
        if not pkg or not rel:
            raise InputError(f"{where}: expected package://PACKAGE/path")
        root = find_package(pkg, search, urdf_path)
        if root is None:
            looked = ", ".join(str(p) for p in search) if search else f"{PACKAGE_PATH_ENV} is not set"
            raise InputError(
                f"{where}: package {pkg!r} not found (searched: {looked}); give the folder that holds it "
                f"with --package-path or {PACKAGE_PATH_ENV}"
            )
        path = root / rel
        if not path.is_file():
            raise InputError(f"{where}: no file {rel!r} in package {pkg!r} ({root})")
        return path.resolve()
    text = filename[len(FILE_SCHEME) :] if filename.startswith(FILE_SCHEME) else filename
    path = Path(text).expanduser()
    if not path.is_absolute():
        path = Path(urdf_path).resolve().parent / path
    if not path.is_file():
        raise InputError(f"{where}: file {path} not found")
    return path.resolve()
