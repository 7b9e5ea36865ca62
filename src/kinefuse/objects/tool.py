"""The `Tool` record: a mesh in the object frame and what the tracker and losses derive from it.

Object frame: origin at the centre of the mesh's axis-aligned bounding box, long axis +z, tip at the +z end.
All lengths in metres. Signed distances are positive inside the solid, negative outside (trimesh's
convention for `trimesh.proximity.signed_distance`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import trimesh
from scipy.spatial.distance import pdist

from kinefuse.errors import InputError
from kinefuse.geometry.rot3 import rotation_to_z
from kinefuse.objects.mjspec import add_to_spec as _add_to_spec

SYMMETRIES = ("none", "axis")
DEFAULT_N_POINTS = 1000
DEFAULT_RGBA = (0.6, 0.6, 0.6, 1.0)
_MM = 1000.0  # millimetres per metre
MAX_TOOL_SIZE_M = 1.0  # a tool longer than this is almost surely a mesh in millimetres
MIN_THICKNESS_M = 1e-4  # a mesh thinner than this every way across (0.1 mm) is flat: no solid to hold
MAX_FLAT_COLOURS = 16  # a mesh with more face colours than this has no one dominant colour


def _vec3(value, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected 3 finite numbers, got shape {arr.shape}")
    return arr


def _points(points, name: str = "points") -> np.ndarray:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim < 1 or arr.shape[-1] != 3:
        raise InputError(f"{name}: expected shape (..., 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: contains NaN or inf")
    return arr


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, dtype=np.float64)
    arr.setflags(write=False)
    return arr


def mesh_diameter(vertices: np.ndarray) -> float:
    """Largest distance (m) between two of the vertices (V, 3); exact, via the convex hull's vertices."""
    vertices = np.asarray(vertices, dtype=np.float64)
    if len(vertices) < 2:
        return 0.0
    try:
        hull_pts = trimesh.convex.convex_hull(vertices).vertices
    except Exception:  # degenerate (flat) point sets: fall back to all vertices
        hull_pts = vertices
    return float(pdist(hull_pts).max())


def sample_model_points(mesh: trimesh.Trimesh, n_points: int, seed: int) -> np.ndarray:
    """(N, 3) points uniformly distributed over the surface (area-weighted), deterministic in `seed`."""
    points, _ = trimesh.sample.sample_surface(mesh, int(n_points), seed=np.random.default_rng(seed))
    return np.asarray(points, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class Tool:
    """A rigid tool in its object frame (metres). Build one with `get_tool` or `Tool.from_mesh`.

    Attributes:
        name: identifier, e.g. "pencil".
        mesh: trimesh, object frame (origin at the bounding-box centre, long axis +z, tip at the +z end),
            watertight for the built-in tools (a mesh file's may not be); `mesh.visual.face_colors` holds
            per-face RGBA (uint8). Treat as read-only.
        convex_parts: convex trimesh pieces (same frame) whose union approximates the solid; for collision.
        model_points: (N, 3) float64 surface samples, fixed seed; for ADD/ADD-S and losses.
        diameter: largest distance between two mesh vertices, m.
        radius: diameter / 2, m.
        tip_point: (3,) the tip (extreme point along +z), object frame, m.
        axis: (3,) unit long axis in the object frame (+z for every tool built here).
        symmetry: "none", or "axis" for continuous rotational symmetry about `axis` through the origin.
        rgba: (4,) base colour in [0, 1] (the colour of the largest surface area).
        part_names: a name per convex part.
        seed: seed used to sample `model_points`.
        textures: `kinefuse.objects.mesh_file.ToolTexture`s over some of the mesh's faces (a mesh file's UV
            textures; none for the built-in tools): the simulator and the hypothesis renderer draw those
            faces with the texture, the others with their face colour.
    """

    name: str
    mesh: trimesh.Trimesh
    convex_parts: list[trimesh.Trimesh]
    model_points: np.ndarray
    diameter: float
    radius: float
    tip_point: np.ndarray
    axis: np.ndarray
    symmetry: str
    rgba: np.ndarray
    part_names: tuple[str, ...] = field(default=())
    seed: int = 0
    textures: tuple = field(default=())

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise InputError("name: must be a non-empty string")
        if not isinstance(self.mesh, trimesh.Trimesh) or len(self.mesh.faces) == 0:
            raise InputError(f"mesh of {self.name!r}: must be a non-empty trimesh.Trimesh")
        if not self.convex_parts or not all(isinstance(p, trimesh.Trimesh) for p in self.convex_parts):
            raise InputError(f"convex_parts of {self.name!r}: need at least one trimesh.Trimesh")
        pts = np.asarray(self.model_points)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0 or not np.all(np.isfinite(pts)):
            raise InputError(f"model_points of {self.name!r}: expected finite (N, 3), got {pts.shape}")
        if not (np.isfinite(self.diameter) and self.diameter > 0):
            raise InputError(f"diameter of {self.name!r}: must be > 0, got {self.diameter}")
        if not np.isclose(self.radius, self.diameter / 2.0):
            raise InputError(f"radius of {self.name!r}: must be diameter / 2")
        axis = _vec3(self.axis, "axis")
        if not np.isclose(np.linalg.norm(axis), 1.0, atol=1e-9):
            raise InputError(f"axis of {self.name!r}: must be a unit vector, got norm {np.linalg.norm(axis)}")
        _vec3(self.tip_point, "tip_point")
        if self.symmetry not in SYMMETRIES:
            raise InputError(f"symmetry of {self.name!r}: must be one of {SYMMETRIES}, got {self.symmetry!r}")
        rgba = np.asarray(self.rgba, dtype=np.float64)
        if rgba.shape != (4,) or np.any(rgba < 0) or np.any(rgba > 1):
            raise InputError(f"rgba of {self.name!r}: expected 4 values in [0, 1]")
        names = self.part_names or tuple(f"part{i}" for i in range(len(self.convex_parts)))
        if len(names) != len(self.convex_parts):
            raise InputError(f"part_names of {self.name!r}: need one name per convex part")
        object.__setattr__(self, "part_names", tuple(names))
        object.__setattr__(self, "textures", _checked_textures(self.name, self.mesh, self.textures))
        object.__setattr__(self, "model_points", _readonly(pts))
        object.__setattr__(self, "tip_point", _readonly(self.tip_point))
        object.__setattr__(self, "axis", _readonly(axis))
        object.__setattr__(self, "rgba", _readonly(rgba))
        object.__setattr__(self, "diameter", float(self.diameter))
        object.__setattr__(self, "radius", float(self.radius))

    # ------------------------------------------------------------------ construction

    @classmethod
    def build(
        cls,
        name: str,
        mesh: trimesh.Trimesh,
        convex_parts: list[trimesh.Trimesh],
        *,
        symmetry: str,
        tip_point,
        part_names: tuple[str, ...] = (),
        rgba=None,
        n_points: int = DEFAULT_N_POINTS,
        seed: int = 0,
        textures: tuple = (),
    ) -> Tool:
        """Derive model points, diameter and base colour from a mesh already in the object frame."""
        if int(n_points) < 1:
            raise InputError(f"n_points: must be >= 1, got {n_points}")
        diameter = mesh_diameter(mesh.vertices)
        if rgba is None:
            rgba = _dominant_rgba(mesh)
        return cls(
            name=name,
            mesh=mesh,
            convex_parts=list(convex_parts),
            model_points=sample_model_points(mesh, n_points, seed),
            diameter=diameter,
            radius=diameter / 2.0,
            tip_point=np.asarray(tip_point, dtype=np.float64),
            axis=np.array([0.0, 0.0, 1.0]),
            symmetry=symmetry,
            rgba=np.asarray(rgba, dtype=np.float64),
            part_names=tuple(part_names),
            seed=int(seed),
            textures=tuple(textures),
        )

    @classmethod
    def from_mesh(
        cls,
        path,
        name: str | None = None,
        symmetry: str = "none",
        axis=None,
        tip_point=None,
        n_points: int = DEFAULT_N_POINTS,
        seed: int = 0,
        *,
        scale: float = 1.0,
        rgba=None,
        n_slabs: int = 8,
    ) -> Tool:
        """Load a user's mesh file (OBJ with MTL and texture, PLY, GLB/GLTF, STL, ...) into the object frame.

        The file is read as it comes (`kinefuse.objects.mesh_file.read_mesh_file`: a scene's parts merged,
        UV textures, vertex and face colours kept), scaled by `scale` (use 0.001 for a file in millimetres),
        rotated so that its long axis is +z and the tip is at the +z end, and translated so that the
        bounding-box centre is the origin.

        Args:
            path: mesh file (or a `MeshFile` already read from one).
            name: tool name; default the file's stem, or for a scan's generic file name (textured.obj,
                model.obj, ...) the folder it is in (`mesh_file.default_tool_name`).
            symmetry: "none" or "axis" (continuous symmetry about the long axis).
            axis: (3,) long axis in the file's frame; default the direction of largest spread of the surface.
            tip_point: (3,) a point at or near the tip in the file's frame (after `scale`), used only to
                choose which end of the axis is +z; default the end with less surface area in its last
                tenth of the length. The stored tip point is then the extreme point along +z (the centroid
                of the vertices within 0.1 mm of the +z end).
            n_points: number of model points; seed: their sampling seed.
            scale: factor applied to the file's coordinates to get metres.
            rgba: base colour (4,) in [0, 1], also the colour of faces the file leaves uncoloured; default
                the file's dominant face colour (the area-weighted mean colour of a textured or
                many-coloured mesh), or grey.
            n_slabs: the convex parts are the hulls of this many slabs cut across the long axis (a single
                part when the mesh is convex); for a mesh that is not watertight, too (an approximation:
                each slab's hull also fills the concavities inside it).

        Raises:
            InputError: missing or unreadable file, a missing or unreadable material file or texture, empty
                mesh, NaN or inf vertices, a flat or degenerate mesh, a tool larger than 1 m (probably
                millimetres), bad arguments.
        """
        from kinefuse.objects.mesh_file import MeshFile, default_tool_name, read_mesh_file

        if symmetry not in SYMMETRIES:
            raise InputError(f"symmetry: must be one of {SYMMETRIES}, got {symmetry!r}")
        if not (np.isfinite(scale) and scale > 0):
            raise InputError(f"scale: must be a positive number, got {scale}")
        if int(n_slabs) < 1:
            raise InputError(f"n_slabs: must be >= 1, got {n_slabs}")
        if rgba is not None:
            rgba = np.asarray(rgba, dtype=np.float64)
            if rgba.shape != (4,) or np.any(rgba < 0) or np.any(rgba > 1):
                raise InputError("rgba: expected 4 values in [0, 1]")
        loaded = path if isinstance(path, MeshFile) else read_mesh_file(path)
        path, where = loaded.path, loaded.where
        mesh = loaded.mesh.copy()
        mesh.apply_scale(float(scale))
        size = float(np.max(mesh.extents))
        if size > MAX_TOOL_SIZE_M:
            raise InputError(
                f"{where}: is {size:.3g} m long after scale={scale}; a tool larger than "
                f"{MAX_TOOL_SIZE_M} m is probably in millimetres (pass scale=0.001)"
            )
        if size <= 0:
            raise InputError(f"{where}: has zero size")
        if not float(mesh.area) > 0:
            raise InputError(f"{where}: every triangle is degenerate (zero area)")
        if not mesh.is_watertight:
            warnings.warn(
                f"mesh {str(path)!r} is not watertight: signed distances and collision parts are approximate "
                f"(collision: the convex hulls of {int(n_slabs)} slabs across the long axis)",
                stacklevel=2,
            )
        colours = np.asarray(mesh.visual.face_colors, dtype=np.uint8).copy()
        if rgba is None:
            rgba = _file_rgba(mesh, loaded.coloured, bool(loaded.textures))
        colours[~loaded.coloured] = np.round(np.asarray(rgba) * 255).astype(np.uint8)
        mesh.visual.face_colors = colours

        T = _frame_from_mesh(mesh, axis, tip_point)
        mesh.apply_transform(T)
        center = mesh.bounds.mean(axis=0)
        mesh.apply_translation(-center)
        thickness = float(np.min(mesh.extents))
        if thickness < MIN_THICKNESS_M:
            raise InputError(
                f"{where}: is flat ({thickness * 1000:.3g} mm thick after scale={scale}); a tool needs a "
                f"volume, at least {MIN_THICKNESS_M * 1000:g} mm across every way"
            )
        parts = _slab_hulls(trimesh.Trimesh(mesh.vertices, mesh.faces, process=False), int(n_slabs))
        z = mesh.vertices[:, 2]
        near_tip = mesh.vertices[z >= z.max() - 1e-4]
        tip = np.array([near_tip[:, 0].mean(), near_tip[:, 1].mean(), z.max()])
        return cls.build(
            name or default_tool_name(path),
            mesh,
            parts,
            symmetry=symmetry,
            tip_point=tip,
            part_names=tuple(f"slab{i}" for i in range(len(parts))),
            rgba=rgba,
            n_points=n_points,
            seed=seed,
            textures=loaded.textures,
        )

    # ------------------------------------------------------------------ queries

    @property
    def length(self) -> float:
        """Extent along the long axis (+z), m."""
        return float(self.mesh.extents[2])

    @property
    def width(self) -> float:
        """Largest extent across the long axis (max of the x and y extents), m."""
        return float(max(self.mesh.extents[0], self.mesh.extents[1]))

    @property
    def face_colors(self) -> np.ndarray:
        """(F, 4) uint8 RGBA per mesh face."""
        return np.asarray(self.mesh.visual.face_colors)

    @cached_property
    def surface(self):
        """The tool's `kinefuse.objects.surface.ToolSurface` (surface samples, normals, KD-tree), built on
        first use and kept: the touch channels of training pairs, evaluations and the Tracker query it."""
        from kinefuse.objects.surface import ToolSurface

        return ToolSurface(self)

    @cached_property
    def _query_mesh(self) -> trimesh.Trimesh:
        """The mesh in millimetres, for proximity queries.

        trimesh's `closest_point` breaks ties between candidate faces whose *squared* distances differ by less
        than 1e-8; in metres that is every face within 0.1 mm, and it then picks a wrong face. In millimetres
        the tie tolerance is harmless.
        """
        return trimesh.Trimesh(self.mesh.vertices * _MM, self.mesh.faces, process=False)

    def closest_surface_points(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest points on the surface to points (..., 3), object frame, m.

        Returns:
            closest (..., 3) m, distance (...) m (unsigned, exact), face index (...) int.
        """
        pts = _points(points)
        lead = pts.shape[:-1]
        flat = pts.reshape(-1, 3)
        if len(flat) == 0:
            return np.zeros(pts.shape), np.zeros(lead), np.zeros(lead, dtype=np.int64)
        closest, dist, face = trimesh.proximity.closest_point(self._query_mesh, flat * _MM)
        return (
            (closest / _MM).reshape(*lead, 3),
            (np.asarray(dist) / _MM).reshape(lead),
            np.asarray(face, dtype=np.int64).reshape(lead),
        )

    def signed_distance(self, points) -> np.ndarray:
        """Signed distance (m) from points (..., 3) in the object frame to the surface -> (...).

        Positive inside the solid, negative outside, zero on the surface (trimesh's sign convention). The
        magnitude is the exact distance to the closest triangle; the sign comes from a ray-parity inside test.
        About 0.1 s for a few hundred points on 2-core CPU.
        """
        pts = _points(points)
        flat = pts.reshape(-1, 3)
        if len(flat) == 0:
            return np.zeros(pts.shape[:-1])
        _, dist, _ = self.closest_surface_points(flat)
        inside = self._query_mesh.contains(flat * _MM)
        sd = np.where(inside & (dist > 0), dist, -dist)
        return sd.reshape(pts.shape[:-1])

    def sdf(self, points) -> np.ndarray:
        """Alias of `signed_distance`: (..., 3) m -> (...) m, positive inside."""
        return self.signed_distance(points)

    def add_to_spec(self, spec, body, **kwargs) -> list:
        """Add the meshes and geoms to a mujoco.MjSpec body; see `kinefuse.objects.mjspec.add_to_spec`."""
        return _add_to_spec(spec, body, self, **kwargs)

    def to_dict(self) -> dict:
        """JSON-ready summary for reports (no mesh arrays); lengths in metres."""
        return {
            "name": self.name,
            "length_m": self.length,
            "width_m": self.width,
            "extents_m": [float(v) for v in self.mesh.extents],
            "diameter_m": self.diameter,
            "radius_m": self.radius,
            "tip_point_m": [float(v) for v in self.tip_point],
            "axis": [float(v) for v in self.axis],
            "symmetry": self.symmetry,
            "rgba": [float(v) for v in self.rgba],
            "n_vertices": len(self.mesh.vertices),
            "n_faces": len(self.mesh.faces),
            "watertight": bool(self.mesh.is_watertight),
            "volume_m3": float(self.mesh.volume) if self.mesh.is_watertight else None,
            "area_m2": float(self.mesh.area),
            "n_model_points": len(self.model_points),
            "model_points_seed": self.seed,
            "convex_parts": list(self.part_names),
            **({"textures": [t.source for t in self.textures]} if self.textures else {}),
        }


def _checked_textures(name: str, mesh: trimesh.Trimesh, textures) -> tuple:
    from kinefuse.objects.mesh_file import ToolTexture

    textures = tuple(textures or ())
    for tex in textures:
        if not isinstance(tex, ToolTexture):
            raise InputError(f"textures of {name!r}: expected ToolTexture, got {type(tex).__name__}")
        if tex.face_index.max() >= len(mesh.faces) or tex.vertex_index.max() >= len(mesh.vertices):
            raise InputError(f"textures of {name!r}: texture {tex.source!r} indexes past the mesh")
    return textures


def _file_rgba(mesh: trimesh.Trimesh, coloured: np.ndarray, textured: bool) -> np.ndarray:
    """The default base colour of a mesh file's tool: grey when the file has no colour; the colour covering
    the largest area of the coloured faces; for a textured mesh or one of more than MAX_FLAT_COLOURS face
    colours (no one colour dominates), their area-weighted mean colour."""
    if not coloured.any():
        return np.asarray(DEFAULT_RGBA, dtype=np.float64)
    colors = np.asarray(mesh.visual.face_colors)[coloured].astype(np.float64)
    area = mesh.area_faces[coloured]
    if textured or len(np.unique(colors, axis=0)) > MAX_FLAT_COLOURS:
        mean = (area[:, None] * colors).sum(axis=0) / max(area.sum(), 1e-300) / 255.0
        return np.clip(mean, 0.0, 1.0)
    sub = trimesh.Trimesh(mesh.vertices, mesh.faces[coloured], process=False)
    sub.visual.face_colors = colors.astype(np.uint8)
    return _dominant_rgba(sub)


def _dominant_rgba(mesh: trimesh.Trimesh) -> np.ndarray:
    """The face colour (RGBA in [0, 1]) that covers the largest area of the mesh."""
    colors = np.asarray(mesh.visual.face_colors)
    uniq, inv = np.unique(colors, axis=0, return_inverse=True)
    area = np.bincount(inv.ravel(), weights=mesh.area_faces, minlength=len(uniq))
    return uniq[int(np.argmax(area))].astype(np.float64) / 255.0


def _surface_covariance(mesh: trimesh.Trimesh) -> np.ndarray:
    """Exact 3x3 covariance (m^2) of a point uniformly distributed over the surface; works for open meshes."""
    tri = mesh.triangles
    area = mesh.area_faces
    total = area.sum()
    s = tri.sum(axis=1)
    mean = (area[:, None] * s / 3.0).sum(axis=0) / total
    # integral of x x^T over a triangle = A/12 (sum_i v_i v_i^T + s s^T), s = sum of its vertices
    second = np.einsum("f,fvi,fvj->ij", area, tri, tri) + np.einsum("f,fi,fj->ij", area, s, s)
    return second / (12.0 * total) - np.outer(mean, mean)


def _frame_from_mesh(mesh: trimesh.Trimesh, axis, tip_point) -> np.ndarray:
    """4x4 rotation taking the long axis to +z with the tip at the +z end.

    Default axis: the direction of largest spread of the surface; default tip end: the end with less surface
    area in its last tenth of the length (a point or a blade is narrower than a handle or a cap).
    """
    if axis is None:
        _, vecs = np.linalg.eigh(_surface_covariance(mesh))
        axis = vecs[:, -1]
        snapped = np.where(np.abs(axis) < 1e-9, 0.0, axis)  # keep an already aligned file unrotated
        if np.count_nonzero(snapped) == 1:
            axis = np.sign(snapped)
    else:
        axis = _vec3(axis, "axis")
        if np.linalg.norm(axis) < 1e-12:
            raise InputError("axis: must be non-zero")
    axis = axis / np.linalg.norm(axis)
    center = mesh.bounds.mean(axis=0)
    if tip_point is not None:
        sign = np.sign(np.dot(_vec3(tip_point, "tip_point") - center, axis))
        if sign == 0:
            raise InputError("tip_point: lies at the centre along the axis, cannot tell which end is the tip")
    else:
        s = (mesh.vertices - center) @ axis
        span = s.max() - s.min()
        sc = (mesh.triangles_center - center) @ axis
        near_pos = mesh.area_faces[sc > s.max() - 0.1 * span].sum()
        near_neg = mesh.area_faces[sc < s.min() + 0.1 * span].sum()
        sign = 1.0 if near_pos <= near_neg else -1.0
    T = np.eye(4)
    T[:3, :3] = rotation_to_z(axis * sign)
    return T


def _slab_hulls(mesh: trimesh.Trimesh, n_slabs: int) -> list[trimesh.Trimesh]:
    """Convex hulls of `n_slabs` slabs of the mesh cut across z; [hull] when the mesh is convex."""
    if mesh.is_convex or n_slabs == 1:
        return [trimesh.convex.convex_hull(mesh.vertices)]
    zmin, zmax = mesh.bounds[:, 2]
    edges = np.linspace(zmin, zmax, n_slabs + 1)
    parts = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        slab = mesh.slice_plane([0, 0, lo], [0, 0, 1], cap=False)
        slab = slab.slice_plane([0, 0, hi], [0, 0, -1], cap=False) if len(slab.faces) else slab
        if len(slab.vertices) < 4:
            continue
        try:
            parts.append(trimesh.convex.convex_hull(slab.vertices))
        except Exception:  # a flat sliver cannot make a 3-D hull; its neighbours cover it
            continue
    return parts or [trimesh.convex.convex_hull(mesh.vertices)]
