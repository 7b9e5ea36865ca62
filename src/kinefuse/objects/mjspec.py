"""Tool meshes for a MuJoCo scene built with `mujoco.MjSpec`.

Collision: one mesh geom per convex part (MuJoCo collides the convex hull of a mesh, so the parts are
exactly what it uses). Visual: the mesh split into one open mesh per face colour (MuJoCo colours a geom with
a single rgba), as non-colliding, massless geoms; the faces a UV texture covers (`tool.textures`) are one mesh
per texture instead, with MuJoCo texture coordinates, a 2-D texture and a material; faces of more than
`MAX_FLAT_COLOURS` colours (a vertex-coloured scan) are baked into one texture of a `FACE_TEXELS` square of
texels per face, so that a mesh of thousands of colours is one geom, not thousands. The built-in tools have
neither: their meshes are one per face colour. Mesh vertices are in the object frame (metres);
MuJoCo re-centres each mesh internally and compensates in the geom frame, so a geom at the body origin
puts the vertices exactly where they are in the object frame: the body frame is the object frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import trimesh

from kinefuse.errors import InputError


class _ToolLike(Protocol):
    """What this module reads of a `kinefuse.objects.tool.Tool` (whose `add_to_spec` calls this module, so the
    dependency points one way: tool -> mjspec)."""

    name: str
    mesh: trimesh.Trimesh
    convex_parts: list[trimesh.Trimesh]
    rgba: np.ndarray
    part_names: tuple[str, ...]
    textures: tuple


COLLISION_GROUP = 3  # MuJoCo geom group of the collision parts (hidden in the viewer by default)
VISUAL_GROUP = 1  # geom group of the coloured visual meshes
MAX_FLAT_COLOURS = 16  # more face colours than this (outside textures) are baked into one texture
FACE_TEXELS = 2  # a baked face colour is a square of this many texels a side (mipmaps keep it unmixed)
WHITE = np.ones(4)


@dataclass(frozen=True)
class MjMesh:
    """One mesh asset. vertices (V, 3) float64 m, object frame; faces (F, 3) int32; rgba (4,) in [0, 1].

    A textured mesh also has texcoords (V, 2) float32 in MuJoCo's convention (u to the right, v down from the
    image's top row) and image (H, W, 3) uint8, row 0 at the top; its rgba is white (the texture as it is).
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    rgba: np.ndarray
    collision: bool
    texcoords: np.ndarray | None = None
    image: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3 or len(self.vertices) < 4:
            raise InputError(f"mesh {self.name!r}: vertices must be (V>=4, 3), got {self.vertices.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or len(self.faces) == 0:
            raise InputError(f"mesh {self.name!r}: faces must be (F>0, 3), got {self.faces.shape}")
        if self.faces.min() < 0 or self.faces.max() >= len(self.vertices):
            raise InputError(f"mesh {self.name!r}: face indices out of range")
        if (self.texcoords is None) != (self.image is None):
            raise InputError(f"mesh {self.name!r}: texcoords and image go together")
        if self.texcoords is not None and self.texcoords.shape != (len(self.vertices), 2):
            raise InputError(f"mesh {self.name!r}: texcoords must be (V, 2), got {self.texcoords.shape}")


def mjspec_meshes(tool: _ToolLike, prefix: str = "") -> list[MjMesh]:
    """The tool's mesh assets: its convex parts (collision=True), then the visual meshes: one per face
    colour (or the baked colours, see the module's docstring), then one per texture.

    Names are `{prefix}{tool.name}_{part}` for collision parts, `{prefix}{tool.name}_visual{k}` (or
    `_visual_colours`, baked) and `{prefix}{tool.name}_texture{j}`.
    """
    out = []
    base = f"{prefix}{tool.name}"
    for part_name, part in zip(tool.part_names, tool.convex_parts, strict=True):
        out.append(
            MjMesh(
                f"{base}_{part_name}",
                np.asarray(part.vertices, dtype=np.float64),
                np.asarray(part.faces, dtype=np.int32),
                np.asarray(tool.rgba, dtype=np.float64),
                True,
            )
        )
    faces, colors = tool.mesh.faces, np.asarray(tool.mesh.visual.face_colors)
    if tool.textures:  # the faces no texture covers
        flat = np.ones(len(faces), dtype=bool)
        for tex in tool.textures:
            flat[tex.face_index] = False
        faces, colors = faces[flat], colors[flat]
    uniq, inv = np.unique(colors, axis=0, return_inverse=True)
    inv = inv.ravel()
    groups = []
    for k, color in enumerate(uniq):
        used, local = np.unique(faces[inv == k], return_inverse=True)
        groups.append((color, used, local))
    # MuJoCo needs 4 vertices a mesh: a colour on fewer (a lone triangle) is baked with the rest
    if len(uniq) > MAX_FLAT_COLOURS or any(len(used) < 4 for _, used, _ in groups):
        out.append(_baked_colours(f"{base}_visual_colours", tool.mesh.vertices, faces, colors))
        groups = []
    for k, (color, used, local) in enumerate(groups):
        out.append(
            MjMesh(
                f"{base}_visual{k}",
                np.asarray(tool.mesh.vertices[used], dtype=np.float64),
                local.reshape(-1, 3).astype(np.int32),
                color.astype(np.float64) / 255.0,
                False,
            )
        )
    for j, tex in enumerate(tool.textures):
        uv = np.asarray(tex.uv, dtype=np.float64)
        out.append(
            MjMesh(
                f"{base}_texture{j}",
                np.asarray(tool.mesh.vertices[tex.vertex_index], dtype=np.float64),
                np.asarray(tex.faces, dtype=np.int32),
                WHITE.copy(),
                False,
                texcoords=np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1).astype(np.float32),
                image=np.asarray(tex.image, dtype=np.uint8),
            )
        )
    return out


def _baked_colours(name: str, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray) -> MjMesh:
    """One textured mesh drawing each face in its flat colour: three vertices of its own per face, all at
    the centre of its FACE_TEXELS square in a square texture of the colours."""
    n = len(faces)
    grid = int(np.ceil(np.sqrt(n)))
    size = grid * FACE_TEXELS
    image = np.zeros((grid, grid, 3), dtype=np.uint8)
    row, col = np.divmod(np.arange(n), grid)
    image[row, col] = colors[:, :3]
    image = np.repeat(np.repeat(image, FACE_TEXELS, axis=0), FACE_TEXELS, axis=1)
    centre = np.stack([(col + 0.5) * FACE_TEXELS / size, (row + 0.5) * FACE_TEXELS / size], axis=1)
    return MjMesh(
        name,
        np.asarray(vertices, dtype=np.float64)[faces.ravel()],
        np.arange(3 * n, dtype=np.int32).reshape(n, 3),
        WHITE.copy(),
        False,
        texcoords=np.repeat(centre, 3, axis=0).astype(np.float32),
        image=np.ascontiguousarray(image),
    )


def add_to_spec(
    spec,
    body,
    tool: _ToolLike,
    prefix: str = "",
    density: float = 700.0,
    visual: bool = True,
    collision: bool = True,
) -> list:
    """Add the tool's meshes to `spec` (mujoco.MjSpec) and its geoms to `body` (mujoco.MjsBody).

    The body frame is the tool's object frame. Collision geoms (group COLLISION_GROUP) carry the mass with
    `density` kg/m^3 (700: wood/plastic); visual geoms (group VISUAL_GROUP) do not collide and weigh nothing.
    Add the joint (e.g. `body.add_freejoint()`) yourself. visual / collision: add those meshes (a renderer
    needs only the visual ones).

    Returns:
        the added MjsGeom objects, collision geoms first.
    """
    import mujoco

    if not (np.isfinite(density) and density > 0):
        raise InputError(f"density: must be > 0 kg/m^3, got {density}")
    geoms = []
    for mesh in mjspec_meshes(tool, prefix):
        if (mesh.collision and not collision) or (not mesh.collision and not visual):
            continue
        asset = spec.add_mesh(
            name=mesh.name,
            uservert=mesh.vertices.ravel().tolist(),
            userface=mesh.faces.ravel().tolist(),
            inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX
            if mesh.collision
            else mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL,
        )
        if mesh.texcoords is not None:
            asset.usertexcoord = mesh.texcoords.ravel().tolist()
        if mesh.collision:
            geom = body.add_geom(
                name=mesh.name,
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=mesh.name,
                density=density,
                rgba=mesh.rgba.tolist(),
                group=COLLISION_GROUP,
            )
        else:
            geom = body.add_geom(
                name=mesh.name,
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=mesh.name,
                contype=0,
                conaffinity=0,
                mass=0.0,
                density=0.0,
                rgba=mesh.rgba.tolist(),
                group=VISUAL_GROUP,
            )
            if mesh.image is not None:
                geom.material = _add_texture(spec, mesh)
        geoms.append(geom)
    return geoms


def _add_texture(spec, mesh: MjMesh) -> str:
    """Add `mesh.image` as a 2-D texture and a material showing it; returns the material's name."""
    import mujoco

    h, w = mesh.image.shape[:2]
    tex = spec.add_texture(
        name=f"{mesh.name}_texture", type=mujoco.mjtTexture.mjTEXTURE_2D, width=w, height=h, nchannel=3
    )
    tex.data = np.ascontiguousarray(mesh.image, dtype=np.uint8).tobytes()
    mat = spec.add_material(name=f"{mesh.name}_material")
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    return mat.name
