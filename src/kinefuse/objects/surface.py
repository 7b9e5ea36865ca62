"""`ToolSurface`: a tool's surface as evenly spread samples with outward normals, for nearest-surface queries.

The touch channels of the haptic tensor (`kinefuse.data.touch`) and the training losses' signed distance
(`kinefuse.train.losses.SurfaceSDF`) both read the surface this way: the nearest sample (a KD-tree) gives the
signed distance of a point as its offset along that sample's outward normal (positive outside), an
approximation within about the sample spacing of the exact distance near the surface.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree

SURFACE_SAMPLES = 4000  # samples on the surface (about 1 mm apart on the pencil)


class ToolSurface:
    """Surface samples (M, 3, object frame, m), their outward unit normals (M, 3) and a KD-tree on them.

    Args:
        tool: a `kinefuse.objects.Tool`. n: samples (trimesh's even sampling). seed: its seed.
    """

    def __init__(self, tool, n: int = SURFACE_SAMPLES, seed: int = 0) -> None:
        pts, faces = trimesh.sample.sample_surface_even(tool.mesh, n, seed=seed)
        self.points = np.asarray(pts, dtype=np.float64)
        self.normals = np.asarray(tool.mesh.face_normals[faces], dtype=np.float64)
        self.tree = cKDTree(self.points)

    def nearest(self, points) -> np.ndarray:
        """Index of the nearest sample of each point (..., 3) -> (...) int."""
        p = np.asarray(points, dtype=np.float64)
        _, idx = self.tree.query(p.reshape(-1, 3))
        return np.asarray(idx, dtype=np.int64).reshape(p.shape[:-1])

    def query(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (..., m, positive outside) and outward normal (..., 3) at the nearest sample of
        each point (..., 3), object frame."""
        p = np.asarray(points, dtype=np.float64)
        idx = self.nearest(p)
        n = self.normals[idx]
        return np.sum((p - self.points[idx]) * n, axis=-1), n
