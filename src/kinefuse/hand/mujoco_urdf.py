"""The hand's URDF as MuJoCo reads it, and meshes in any format trimesh opens.

MuJoCo's URDF importer reads STL, OBJ and MSH meshes by file name relative to one mesh folder. A maker's URDF
names `package://` meshes, often Collada (.dae) or PLY, and may hang the palm below a mount or an arm.
`mujoco_urdf_text(hand)` returns URDF text MuJoCo compiles: every mesh by its absolute resolved path
(`HandSpec.mesh_files`), meshes MuJoCo cannot read converted to STL by trimesh into a cache folder (never next
to the user's files), only the palm's subtree kept (the palm becomes the root), and the `<mujoco>` compiler
block that keeps visual geoms and fixed-joint links. A URDF that needs none of this (ours) is passed through
with only the compiler block put in, so its scene is exactly what it was.

The cache folder is `$KINEFUSE_MESH_CACHE`, else `<tmp>/kinefuse-mesh-cache`; a converted mesh is named by the
sha256 of its source file, written atomically, and reused.
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from kinefuse.errors import InputError

MESH_CACHE_ENV = "KINEFUSE_MESH_CACHE"
MUJOCO_MESH_SUFFIXES = (".stl", ".obj", ".msh")  # what MuJoCo's mesh loader reads (any case)
_COMPILER = '<compiler discardvisual="false" fusestatic="false" balanceinertia="true"{extra}/>'


def mesh_cache_dir() -> Path:
    """Folder of converted meshes ($KINEFUSE_MESH_CACHE, else <tmp>/kinefuse-mesh-cache)."""
    env = os.environ.get(MESH_CACHE_ENV, "").strip()
    return Path(env) if env else Path(tempfile.gettempdir()) / "kinefuse-mesh-cache"


def _collada_unit_m(path: Path) -> float:
    """The `<asset><unit meter>` of a Collada file (1.0 when absent): trimesh reads it but does not scale."""
    try:
        for _, el in ET.iterparse(path, events=("start",)):
            tag = el.tag.rsplit("}", 1)[-1]
            if tag == "unit":
                return float(el.get("meter", "1"))
            if tag.startswith("library_"):
                break
    except (ET.ParseError, ValueError, OSError):
        pass
    return 1.0


def load_mesh(path: str | os.PathLike, what: str = "mesh"):
    """A mesh file as one `trimesh.Trimesh` in the file's units converted to metres (Collada `unit` applied).

    Raises:
        InputError: unreadable or empty, naming the file and `what` it is.
    """
    import trimesh

    path = Path(path)
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh and pycollada raise many types for unreadable files
        raise InputError(f"{path}: cannot read the {what} ({type(exc).__name__}: {exc})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(f"{path}: the {what} has no triangles")
    if path.suffix.lower() == ".dae":
        unit = _collada_unit_m(path)
        if unit != 1.0:
            mesh.apply_scale(unit)
    return mesh


def mujoco_mesh_file(path: str | os.PathLike, what: str = "mesh") -> Path:
    """`path` itself when MuJoCo reads its format, else an STL conversion of it in the cache folder."""
    path = Path(path)
    if path.suffix.lower() in MUJOCO_MESH_SUFFIXES:
        return path
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:20]
    out = mesh_cache_dir() / f"{path.stem}-{digest}.stl"
    if out.is_file():
        return out
    mesh = load_mesh(path, what)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.stem}-", suffix=".stl")
        with os.fdopen(fd, "wb") as f:
            f.write(mesh.export(file_type="stl"))
        os.replace(tmp, out)
    except OSError as exc:
        raise InputError(
            f"{path}: cannot write its MuJoCo conversion to {out.parent} ({exc.strerror or exc}); "
            f"set {MESH_CACHE_ENV} to a writable folder"
        ) from None
    return out


def _needs_rewrite(hand) -> bool:
    if hand.palm_link != _root_link(hand.urdf_path):
        return True
    for name, src in hand.mesh_files:
        rel = Path(name)
        if "://" in name or rel.is_absolute() or src.suffix.lower() not in MUJOCO_MESH_SUFFIXES:
            return True
        if (Path(hand.urdf_path).resolve().parent / rel).resolve() != src:
            return True
    return False


def _root_link(urdf_path: Path) -> str:
    root = ET.parse(urdf_path).getroot()
    children = {j.find("child").get("link") for j in root.iter("joint") if j.find("child") is not None}
    return next(link.get("name") for link in root.iter("link") if link.get("name") not in children)


def mujoco_urdf_text(hand) -> str:
    """URDF text of `hand` (a HandSpec) for `mujoco.MjSpec.from_string` (see the module docstring).

    Raises:
        InputError: a mesh that cannot be read or converted.
    """
    path = Path(hand.urdf_path)
    text = path.read_text()
    if not _needs_rewrite(hand):
        block = "<mujoco>" + _COMPILER.format(extra=f' meshdir="{path.resolve().parent}/"') + "</mujoco>"
        if "<mujoco>" in text:
            return re.sub(r"<mujoco>.*?</mujoco>", block, text, count=1, flags=re.S)
        return re.sub(r"(<robot[^>]*>)", r"\1" + block, text, count=1)

    robot = ET.fromstring(text)
    keep = set(hand.kinematics.links)
    for el in list(robot):
        if el.tag == "mujoco":
            robot.remove(el)
        elif el.tag == "link" and el.get("name") not in keep:
            robot.remove(el)
        elif el.tag == "joint":
            child = el.find("child")
            if child is None or child.get("link") not in keep or el.find("parent").get("link") not in keep:
                robot.remove(el)
    files = dict(hand.mesh_files)
    for link in robot.iter("link"):
        for mesh in link.iter("mesh"):
            name = mesh.get("filename", "")
            if name not in files:
                raise InputError(f"{path}: link {link.get('name')!r} mesh {name!r} was not resolved")
            mesh.set("filename", str(mujoco_mesh_file(files[name], f"mesh of link {link.get('name')!r}")))
    mj = ET.Element("mujoco")
    mj.append(ET.fromstring(_COMPILER.format(extra=' strippath="false"')))
    robot.insert(0, mj)
    return ET.tostring(robot, encoding="unicode")


def mesh_vertices(path: Path, scale: np.ndarray) -> np.ndarray:
    """(N, 3) float64 vertices of a mesh file in metres, URDF `scale` applied."""
    return np.asarray(load_mesh(path).vertices, dtype=np.float64) * np.asarray(scale, dtype=np.float64)
