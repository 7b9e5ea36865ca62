"""A tool's mesh file read as it comes (`read_mesh_file`): every part merged into one mesh, its look kept.

What a file may hold: one mesh or a scene of several parts (OBJ objects and materials, glTF/GLB nodes, PLY,
STL: what trimesh reads). The parts are merged into one mesh in the file's frame, each glTF node's transform
applied; vertices that coincide (an OBJ's vertices split at texture seams, parts that touch) are merged for
the geometry, so a closed surface stays watertight. The look, per part:

- a UV texture (an OBJ's MTL `map_Kd`, a glTF material's base colour texture): kept as a `ToolTexture` over
  the faces it covers, the image as it is (a material colour factor is not applied over it) and no larger than
  `MAX_TEXTURE_PX` on a side (a larger image is downsampled, Lanczos); each face also gets the texture's
  colour at its centre as a flat colour (for `Tool.face_colors` and `Tool.rgba`);
- per-vertex colours (PLY, OBJ, glTF COLOR_0): averaged per face (trimesh's rule) into face colours;
- per-face colours: as they are;
- a material colour without a texture: every face of the part gets it;
- nothing: the faces are left uncoloured (`MeshFile.coloured` False) for the caller to paint.

Anything unusable is refused with an `InputError` in one line naming the file and the reason: the file
missing or unreadable, no triangles, a NaN or inf vertex, the material file or a texture that an OBJ or a
glTF file names missing or unreadable.
"""

from __future__ import annotations

import json
import struct
import warnings
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import trimesh

from kinefuse.errors import InputError

MAX_TEXTURE_PX = 1024  # a texture is kept at most this large on a side (finer than the camera sees a tool)
#: file stems (and folders) that name a scan's layout rather than the tool: the tool is named after the
#: folder above (YCB's 030_fork/google_16k/textured.obj is "030_fork")
GENERIC_NAMES = frozenset(
    {"textured", "nontextured", "model", "models", "mesh", "meshes", "scene", "untitled", "object",
     "model_normalized", "google_16k", "google_64k", "google_512k", "tsdf", "poisson"}
)  # fmt: skip


def default_tool_name(path: str | Path) -> str:
    """The tool name of a mesh file: its stem, or the nearest folder above it whose name is not a generic
    scan layout name (`GENERIC_NAMES`): `my_tool.stl` is "my_tool", `030_fork/google_16k/textured.obj` is
    "030_fork"."""
    path = Path(path).expanduser().resolve()
    name, parent = path.stem, path.parent
    while name.lower() in GENERIC_NAMES and parent.name:
        name, parent = parent.name, parent.parent
    return name


def _readonly(arr, dtype) -> np.ndarray:
    out = np.array(arr, dtype=dtype)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class ToolTexture:
    """A UV texture over some faces of a tool's mesh.

    Attributes:
        face_index: (F_k,) int64, the faces of the tool's mesh it covers.
        vertex_index: (V_k,) int64, the tool mesh's vertex of each of its vertices (a vertex on a texture seam
            appears once per side).
        faces: (F_k, 3) int64 into its own vertices; face j is the tool mesh's face `face_index[j]`.
        uv: (V_k, 2) float64 texture coordinates, OBJ and glTF-as-read-by-trimesh convention: u to the right,
            v up from the image's bottom row; outside [0, 1] the image repeats.
        image: (H, W, 3) uint8 RGB, row 0 at the top.
        source: where the image came from (a file name, or the mesh file's for an embedded one).
    """

    face_index: np.ndarray
    vertex_index: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    image: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        fi, vi = np.asarray(self.face_index), np.asarray(self.vertex_index)
        faces, uv, image = np.asarray(self.faces), np.asarray(self.uv), np.asarray(self.image)
        if fi.ndim != 1 or len(fi) == 0 or faces.shape != (len(fi), 3):
            raise InputError(f"texture {self.source!r}: faces must be (F, 3) with one face_index each")
        if vi.ndim != 1 or uv.shape != (len(vi), 2) or not np.all(np.isfinite(uv)):
            raise InputError(f"texture {self.source!r}: uv must be finite (V, 2) with one vertex_index each")
        if faces.min() < 0 or faces.max() >= len(vi):
            raise InputError(f"texture {self.source!r}: face indices out of range")
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8 or min(image.shape[:2]) < 1:
            raise InputError(f"texture {self.source!r}: image must be (H, W, 3) uint8, got {image.shape}")
        object.__setattr__(self, "face_index", _readonly(fi, np.int64))
        object.__setattr__(self, "vertex_index", _readonly(vi, np.int64))
        object.__setattr__(self, "faces", _readonly(faces, np.int64))
        object.__setattr__(self, "uv", _readonly(uv, np.float64))
        object.__setattr__(self, "image", _readonly(image, np.uint8))

    def colours_at(self, uv) -> np.ndarray:
        """(N, 3) uint8: the texel under each texture coordinate (N, 2) (nearest texel, repeating)."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        inside = (uv >= 0.0) & (uv <= 1.0)
        uv = np.where(inside, uv, np.mod(uv, 1.0))
        h, w = self.image.shape[:2]
        col = np.clip((uv[:, 0] * w).astype(np.int64), 0, w - 1)
        row = np.clip(((1.0 - uv[:, 1]) * h).astype(np.int64), 0, h - 1)
        return self.image[row, col]

    def face_colours(self) -> np.ndarray:
        """(F_k, 3) uint8: the texture's colour at the centre (in texture space) of each face it covers."""
        return self.colours_at(self.uv[self.faces].mean(axis=1))


@dataclass(frozen=True, eq=False)
class MeshFile:
    """A mesh file as read: the merged mesh in the file's frame and units, with (F, 4) uint8 face colours,
    which faces the file coloured, its textures, and how many parts it had."""

    path: Path
    mesh: trimesh.Trimesh
    coloured: np.ndarray
    textures: tuple[ToolTexture, ...]
    n_parts: int

    @property
    def where(self) -> str:
        return f"mesh path {str(self.path)!r}"


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def _check_image(where: str, image: Path, named_in: str) -> None:
    from PIL import Image

    if not image.is_file():
        raise InputError(f"{where}: the texture {str(image)!r} named in {named_in} does not exist")
    try:
        with Image.open(image) as im:
            im.verify()
    except Exception as exc:  # PIL raises many types for a broken image
        raise InputError(
            f"{where}: the texture {str(image)!r} cannot be read as an image ({_one_line(exc)})"
        ) from None


def _named_file(folder: Path, name: str, last_word: bool = True) -> Path | None:
    """The file an OBJ or MTL line names, or None: the name as written, else (`last_word`) its last word
    (after options such as `-s 1 1 1`), else either's file name in `folder` (a path from another machine)."""
    name = name.strip().replace("\\", "/")
    words = name.split()
    candidates = [name, *(words[-1:] if last_word else [])]
    candidates += [Path(c).name for c in candidates]
    for c in candidates:
        if c and (folder / c).is_file():
            return folder / c
    return None


def _check_obj(path: Path, where: str) -> dict[str, Path]:
    """The material files an OBJ names (`mtllib`) and the textures they name (`map_Kd`) exist and read:
    trimesh would load the mesh without them, untextured, with a warning at most. Returns the texture of each
    material that has one, by material name."""
    try:
        text = path.read_text(errors="replace")
    except OSError as exc:
        raise InputError(f"{where}: cannot be read ({exc.strerror})") from None
    textures: dict[str, Path] = {}
    for line in text.splitlines():
        if not line.startswith("mtllib"):
            continue
        rest = line[len("mtllib") :].strip()
        if not rest:
            continue
        one = _named_file(path.parent, rest, last_word=False)
        mtls = [one] if one else [_named_file(path.parent, w, False) for w in rest.split()]  # several names
        if not all(mtls):
            raise InputError(
                f"{where}: the material file {str(path.parent / rest)!r} it names (mtllib) does not exist"
            )
        for mtl in mtls:
            material = ""
            for mline in mtl.read_text(errors="replace").splitlines():
                words = mline.split()
                if len(words) >= 2 and words[0].lower() == "newmtl":
                    material = mline.strip()[len(words[0]) :].strip()
                elif len(words) >= 2 and words[0].lower() == "map_kd":
                    named = mline.strip()[len(words[0]) :].strip()
                    image = _named_file(mtl.parent, named) or mtl.parent / words[-1].replace("\\", "/")
                    _check_image(where, image, mtl.name)
                    textures[material] = image
    return textures


def _gltf_json(path: Path) -> dict | None:
    """The JSON of a .gltf, or of a .glb's first chunk; None when it is not one (trimesh then says why)."""
    try:
        raw = path.read_bytes()
        if path.suffix.lower() == ".gltf":
            return json.loads(raw)
        if raw[:4] != b"glTF" or len(raw) < 20:
            return None
        length, kind = struct.unpack("<I4s", raw[12:20])
        return json.loads(raw[20 : 20 + length]) if kind == b"JSON" else None
    except (OSError, ValueError, struct.error):
        return None


def _check_gltf(path: Path, where: str) -> None:
    """The external buffers and images a glTF names exist (and the images read)."""
    doc = _gltf_json(path)
    if not isinstance(doc, dict):
        return
    for key in ("buffers", "images"):
        for item in doc.get(key) or []:
            uri = item.get("uri") if isinstance(item, dict) else None
            if not isinstance(uri, str) or not uri or uri.startswith("data:"):
                continue
            target = path.parent / uri
            if not target.exists():  # a URI escapes spaces and the like (%20)
                target = path.parent / unquote(uri)
            if key == "images":
                _check_image(where, target, path.name)
            elif not target.is_file():
                raise InputError(f"{where}: the buffer {str(target)!r} it names does not exist")


def _material_image(material):
    """The colour texture of a trimesh material (PIL image) or None: a PBR material's base colour texture, a
    simple (OBJ) material's image."""
    if material is None:
        return None
    image = getattr(material, "baseColorTexture", None)
    if image is None:
        image = getattr(material, "image", None)
    return image


def _image_array(image) -> np.ndarray:
    """A PIL image (or array) as (H, W, 3) uint8, downsampled to at most MAX_TEXTURE_PX on a side."""
    from PIL import Image

    if not isinstance(image, Image.Image):
        image = Image.fromarray(np.asarray(image))
    image = image.convert("RGB")
    w, h = image.size
    if max(w, h) > MAX_TEXTURE_PX:
        s = MAX_TEXTURE_PX / max(w, h)
        image = image.resize((max(1, round(w * s)), max(1, round(h * s))), Image.Resampling.LANCZOS)
    return np.asarray(image, dtype=np.uint8).copy()


def _part_look(g: trimesh.Trimesh, named: dict[str, Path]):
    """(face colours (F, 4) uint8 or None, (uv, image key, image) or None) of one part; `named`: the texture
    files of an OBJ's materials, for those trimesh does not find (options before the name, a Windows path)."""
    from PIL import Image

    visual = g.visual
    kind = getattr(visual, "kind", None)
    if kind == "texture":
        material = getattr(visual, "material", None)
        image = _material_image(material)
        if image is None and getattr(material, "name", None) in named:
            image = Image.open(named[material.name])
        uv = getattr(visual, "uv", None)
        if image is not None and uv is not None and len(uv) == len(g.vertices) and np.all(np.isfinite(uv)):
            return None, (np.asarray(uv, dtype=np.float64), id(image), image)
        color = getattr(material, "main_color", None) if material is not None else None
        if color is None:
            return None, None
        return np.tile(np.asarray(color, dtype=np.uint8).reshape(1, 4), (len(g.faces), 1)), None
    if kind in ("vertex", "face"):
        return np.asarray(visual.face_colors, dtype=np.uint8), None
    return None, None


def _check_references(path: Path, where: str) -> dict[str, Path]:
    """Check the files a mesh file names; returns the textures an OBJ's materials name."""
    suffix = path.suffix.lower()
    if suffix == ".obj":
        return _check_obj(path, where)
    if suffix in (".gltf", ".glb"):
        _check_gltf(path, where)
    return {}


def read_mesh_file(path: str | Path) -> MeshFile:
    """Read a mesh file as it comes; see the module's docstring.

    Raises:
        InputError: one line naming the file and the reason it cannot be used.
    """
    path = Path(path)
    where = f"mesh path {str(path)!r}"
    if not path.is_file():
        raise InputError(f"{where}: file does not exist")
    named_textures = _check_references(path, where)
    try:
        # unprocessed first: processing drops the faces of a NaN or inf vertex without a word, leaving a
        # different mesh (or a wrong size)
        scene = trimesh.load(path, force="scene", process=False)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise InputError(f"{where}: cannot be read as a mesh ({_one_line(exc)})") from None
    parts = []
    for node in scene.graph.nodes_geometry:
        transform, geom_name = scene.graph[node]
        g = scene.geometry.get(geom_name)
        if isinstance(g, trimesh.Trimesh) and len(g.faces):
            parts.append((str(node), np.asarray(transform, dtype=np.float64), g))
    for node, _, g in parts:
        v = np.asarray(g.vertices, dtype=np.float64)
        bad = np.nonzero(~np.all(np.isfinite(v), axis=1))[0]
        if bad.size:
            part = f" of part {node!r}" if len(parts) > 1 else ""
            raise InputError(f"{where}: vertex {int(bad[0]) + 1} (of {len(v)}){part} is NaN or inf")
    vertices, faces, colours, coloured = [], [], [], []
    textured: dict[int, dict] = {}  # image key -> the faces, vertices and uv it covers
    n_v = n_f = 0
    for _, transform, g in parts:
        with np.errstate(invalid="ignore"):  # a scan's NaN vertex normals (031_spoon's) are not used
            g.process()  # what trimesh.load does by default: merge duplicate vertices (UV seams kept apart)
        v = np.asarray(g.vertices, dtype=np.float64)
        if not np.array_equal(transform, np.eye(4)):
            v = trimesh.transform_points(v, transform)
        fc, tex = _part_look(g, named_textures)
        nf = len(g.faces)
        vertices.append(v)
        faces.append(np.asarray(g.faces, dtype=np.int64) + n_v)
        colours.append(fc if fc is not None else np.zeros((nf, 4), np.uint8))
        coloured.append(np.full(nf, fc is not None or tex is not None))
        if tex is not None:
            uv, key, image = tex
            entry = textured.setdefault(key, {"image": image, "faces": [], "uv": [], "v0": []})
            entry["faces"].append(np.arange(n_f, n_f + nf))
            entry["uv"].append(uv)
            entry["v0"].append(np.arange(n_v, n_v + len(v)))
        n_v += len(v)
        n_f += nf
    if n_f == 0 or n_v < 4:
        raise InputError(f"{where}: contains no triangles")
    if named_textures and not textured:  # named, found and readable, yet not applied
        first = str(next(iter(named_textures.values())))
        warnings.warn(
            f"{where}: the texture {first!r} its material names is not used (the mesh has no valid texture "
            "coordinates): the mesh is drawn in flat colours",
            stacklevel=3,
        )
    V = np.vstack(vertices)
    F = np.vstack(faces)
    # the geometry merges coinciding vertices (exactly equal), in order of first appearance
    _, first, inverse = np.unique(V, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    merged = rank[inverse.ravel()]
    colours = np.vstack(colours)
    textures = []
    for entry in textured.values():
        face_index = np.concatenate(entry["faces"])
        file_vertices = np.concatenate(entry["v0"])
        local = np.full(n_v, -1, dtype=np.int64)
        local[file_vertices] = np.arange(len(file_vertices))
        tex = ToolTexture(
            face_index=face_index,
            vertex_index=merged[file_vertices],
            faces=local[F[face_index]],
            uv=np.vstack(entry["uv"]),
            image=_image_array(entry["image"]),
            source=_image_source(entry["image"], path),
        )
        colours[face_index, :3] = tex.face_colours()
        colours[face_index, 3] = 255
        textures.append(tex)
    mesh = trimesh.Trimesh(V[first[order]], merged[F], process=False)
    mesh.visual.face_colors = colours
    return MeshFile(path, mesh, np.concatenate(coloured), tuple(textures), len(parts))


def _image_source(image, path: Path) -> str:
    name = getattr(image, "filename", None)
    return Path(name).name if isinstance(name, str) and name else path.name
