"""Watertight tool meshes lofted through star-shaped cross-sections stacked along +z.

A tool is described by rings: ring k lies in the plane z = z_k and has M vertices at the fixed angles
theta_i = 2 pi i / M (counter-clockwise about +z), at radial distances rho_k[i] from the z axis (metres).
Consecutive rings are joined by quads; the first and last rings are closed by a planar fan (or are a single
apex point when all their radii are zero). Two rings may share a height, which makes an annular step; the
step must be strictly outward or strictly inward at every angle so that no face is degenerate or twisted.

Each interval between rings gets a colour per angular column, so a band (all columns) or a painted flat
(some columns) is a plain assignment. A convex part is the hull of a contiguous run of rings: the union of
the parts approximates the solid and has exactly its bounds (hull vertices are mesh vertices).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

from kinefuse.errors import InputError


def ring_angles(m: int) -> np.ndarray:
    """Angles (M,) rad of the ring vertices, theta_i = 2 pi i / M."""
    return 2.0 * np.pi * np.arange(m) / m


def regular_polygon_radius(theta: np.ndarray, n_sides: int, circumradius: float) -> np.ndarray:
    """Radial distance (same shape as theta) of a regular polygon with a corner at theta = 0.

    Args:
        theta: angles, rad.
        n_sides: number of sides.
        circumradius: centre-to-corner distance, m.
    """
    sector = 2.0 * np.pi / n_sides
    apothem = circumradius * np.cos(sector / 2.0)
    offset = np.mod(theta, sector) - sector / 2.0
    return apothem / np.cos(offset)


@dataclass
class LoftBuilder:
    """Accumulates rings, interval colours and convex-part ranges; `build()` makes the mesh.

    Attributes:
        m: vertices per ring (angular resolution).
        rings: list of (z, rho (M,)) in metres.
        colors: list of (M, 4) uint8 RGBA, one per interval between ring k and k+1.
        cap_colors: RGBA uint8 of the bottom and top caps.
        parts: list of (name, first ring index, last ring index), inclusive.
    """

    m: int
    rings: list[tuple[float, np.ndarray]] = field(default_factory=list)
    colors: list[np.ndarray] = field(default_factory=list)
    cap_colors: list[np.ndarray] = field(default_factory=lambda: [np.zeros(4, np.uint8)] * 2)
    parts: list[tuple[str, int, int]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.m < 3:
            raise InputError(f"m: need at least 3 vertices per ring, got {self.m}")
        self.theta = ring_angles(self.m)

    def ring(self, z: float, rho: float | np.ndarray, color=None) -> int:
        """Add a ring at height z (m) with radii rho (scalar or (M,), m); return its index.

        `color` (RGBA, or (M, 4) per column) paints the interval from the previous ring to this one.
        """
        rho = np.broadcast_to(np.asarray(rho, dtype=np.float64), (self.m,)).copy()
        if np.any(rho < 0) or not np.all(np.isfinite(rho)):
            raise InputError(f"ring at z={z}: radii must be finite and >= 0")
        if self.rings:
            if z < self.rings[-1][0]:
                raise InputError(f"ring at z={z}: heights must not decrease")
            if color is None:
                raise InputError(f"ring at z={z}: needs the colour of the interval below it")
            self.colors.append(np.broadcast_to(np.asarray(color, np.uint8), (self.m, 4)).copy())
        self.rings.append((float(z), rho))
        return len(self.rings) - 1

    def part(self, name: str, first: int, last: int) -> None:
        """Declare rings first..last (inclusive) as one convex collision part."""
        self.parts.append((name, first, last))

    def build(self) -> tuple[trimesh.Trimesh, list[tuple[str, trimesh.Trimesh]]]:
        """Make the watertight mesh (face colours set) and the named convex parts, in the loft frame."""
        m, n_rings = self.m, len(self.rings)
        if n_rings < 2:
            raise InputError("rings: need at least 2 rings")
        cos_t, sin_t = np.cos(self.theta), np.sin(self.theta)
        is_apex = [bool(np.all(rho == 0.0)) for _, rho in self.rings]
        if any(is_apex[1:-1]):
            raise InputError("rings: only the first or last ring may be an apex (all radii 0)")
        verts, ring_idx = [], []
        for (z, rho), apex in zip(self.rings, is_apex, strict=True):
            start = sum(len(v) for v in verts)
            if apex:
                verts.append(np.array([[0.0, 0.0, z]]))
                ring_idx.append(np.full(m, start))
            else:
                verts.append(np.column_stack([rho * cos_t, rho * sin_t, np.full(m, z)]))
                ring_idx.append(start + np.arange(m))
        faces, face_colors = [], []
        nxt = np.roll(np.arange(m), -1)
        for k in range(n_rings - 1):
            a, b = ring_idx[k], ring_idx[k + 1]
            col = self.colors[k]
            if not is_apex[k]:
                faces.append(np.column_stack([a, a[nxt], b[nxt]]))
                face_colors.append(col)
            if not is_apex[k + 1]:
                faces.append(np.column_stack([a, b[nxt], b]))
                face_colors.append(col)
        n_v = sum(len(v) for v in verts)
        for end, center_z in ((0, self.rings[0][0]), (n_rings - 1, self.rings[-1][0])):
            if is_apex[end]:
                continue
            verts.append(np.array([[0.0, 0.0, center_z]]))
            r = ring_idx[end]
            c = np.full(m, n_v)
            faces.append(np.column_stack([c, r[nxt], r]) if end == 0 else np.column_stack([c, r, r[nxt]]))
            face_colors.append(np.broadcast_to(self.cap_colors[0 if end == 0 else 1], (m, 4)))
            n_v += 1
        mesh = trimesh.Trimesh(np.vstack(verts), np.vstack(faces), process=False)
        mesh.visual.face_colors = np.vstack(face_colors)
        if mesh.area_faces.min() <= 1e-14:
            raise InputError("rings: the loft has a degenerate face (a step with equal radii)")
        if not (mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0):
            raise InputError("rings: the loft is not a closed outward-facing surface")
        vertices = mesh.vertices
        parts = []
        for name, first, last in self.parts:
            idx = np.unique(np.concatenate([ring_idx[k] for k in range(first, last + 1)]))
            hull = trimesh.convex.convex_hull(vertices[idx])
            parts.append((name, hull))
        return mesh, parts
