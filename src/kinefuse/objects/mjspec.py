"""Tool meshes for a MuJoCo scene built with `mujoco.MjSpec`.

Collision: one mesh geom per convex part (MuJoCo collides the convex hull of a mesh, so the parts are
exactly what it uses). Visual: the watertight mesh split into one open mesh per face colour (MuJoCo colours a
geom with a single rgba), as non-colliding, massless geoms. Mesh vertices are in the object frame (metres);
MuJoCo re-centres each mesh internally and compensates in the geom frame, so a geom at the body origin
puts the vertices exactly where they are in the object frame: the body frame is the object frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from kinefuse.errors import InputError

if TYPE_CHECKING:  # annotations only: Tool.add_to_spec calls this module, so no import back at run time
    from kinefuse.objects.tool import Tool

COLLISION_GROUP = 3  # MuJoCo geom group of the collision parts (hidden in the viewer by default)
VISUAL_GROUP = 1  # geom group of the coloured visual meshes


@dataclass(frozen=True)
class MjMesh:
    """One mesh asset. vertices (V, 3) float64 m, object frame; faces (F, 3) int32; rgba (4,) in [0, 1]."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    rgba: np.ndarray
    collision: bool

    def __post_init__(self) -> None:
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3 or len(self.vertices) < 4:
            raise InputError(f"mesh {self.name!r}: vertices must be (V>=4, 3), got {self.vertices.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or len(self.faces) == 0:
            raise InputError(f"mesh {self.name!r}: faces must be (F>0, 3), got {self.faces.shape}")
        if self.faces.min() < 0 or self.faces.max() >= len(self.vertices):
            raise InputError(f"mesh {self.name!r}: face indices out of range")


def mjspec_meshes(tool: Tool, prefix: str = "") -> list[MjMesh]:
    """The tool's mesh assets: its convex parts (collision=True) then one visual mesh per face colour.

    Names are `{prefix}{tool.name}_{part}` for collision parts and `{prefix}{tool.name}_visual{k}`.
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
    colors = np.asarray(tool.mesh.visual.face_colors)
    uniq, inv = np.unique(colors, axis=0, return_inverse=True)
    inv = inv.ravel()
    for k, color in enumerate(uniq):
        faces = tool.mesh.faces[inv == k]
        used, local = np.unique(faces, return_inverse=True)
        out.append(
            MjMesh(
                f"{base}_visual{k}",
                np.asarray(tool.mesh.vertices[used], dtype=np.float64),
                local.reshape(-1, 3).astype(np.int32),
                color.astype(np.float64) / 255.0,
                False,
            )
        )
    return out


def add_to_spec(
    spec,
    body,
    tool: Tool,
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
        spec.add_mesh(
            name=mesh.name,
            uservert=mesh.vertices.ravel().tolist(),
            userface=mesh.faces.ravel().tolist(),
            inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX
            if mesh.collision
            else mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL,
        )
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
        geoms.append(geom)
    return geoms
