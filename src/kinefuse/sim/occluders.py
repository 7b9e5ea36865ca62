"""Physical occluders: static primitives (box, cylinder, sphere) between the camera and the tool.

They are visual only for physics (contype = conaffinity = 0, no joint: fixed in the world), so they never push
the hand or the tool, but they are real scene geometry for RGB, depth and segmentation. Each occluder has a
size level in [0, 1] (the paper's "objects of increasing size"): the characteristic radius grows linearly from
OCCLUDER_RADIUS_RANGE_M[0] to [1] with it. The description is a JSON-able list of dicts (`describe`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinefuse.errors import InputError
from kinefuse.geometry.rot3 import quat_wxyz_from_z_to
from kinefuse.sim import constants as C

KINDS = ("box", "cylinder", "sphere")
OCCLUDER_RADIUS_RANGE_M = (0.008, 0.04)  # (m) characteristic half-size at size level 0 and 1
OCCLUDER_COUNT_RANGE = (1, 2)  # occluders per occluded episode (inclusive)
OCCLUDER_DEPTH_FRACTION = (0.45, 0.75)  # position along the camera -> tool segment (0 = camera, 1 = tool)
OCCLUDER_LATERAL_SPREAD = 1.2  # lateral offset from the ray, in units of the occluder radius (uniform disc)


@dataclass(frozen=True)
class Occluder:
    """One static occluder in the world frame.

    Attributes:
        kind: "box", "cylinder" or "sphere".
        size_level: in [0, 1]; radius_m grows with it.
        size_m: MuJoCo geom size, m (box: 3 half-sizes; cylinder: radius, half-length; sphere: radius).
        pos_world_m: (3,) centre, m.
        quat_wxyz: (4,) orientation, w first.
        rgba: (4,) colour in [0, 1].
    """

    kind: str
    size_level: float
    size_m: tuple[float, ...]
    pos_world_m: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    rgba: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InputError(f"occluder kind: must be one of {KINDS}, got {self.kind!r}")
        n_size = {"box": 3, "cylinder": 2, "sphere": 1}[self.kind]
        vals = np.asarray(self.size_m, dtype=np.float64)
        if vals.shape != (n_size,) or not np.all(np.isfinite(vals)) or np.any(vals <= 0):
            raise InputError(
                f"occluder size_m: {self.kind} needs {n_size} positive sizes, got {self.size_m!r}"
            )
        for name, n in (("pos_world_m", 3), ("quat_wxyz", 4), ("rgba", 4)):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != (n,) or not np.all(np.isfinite(arr)):
                raise InputError(f"occluder {name}: expected {n} finite numbers, got {getattr(self, name)!r}")

    def to_dict(self) -> dict:
        """JSON-able description."""
        return {
            "kind": self.kind,
            "size_level": float(self.size_level),
            "size_m": [float(v) for v in self.size_m],
            "pos_world_m": [float(v) for v in self.pos_world_m],
            "quat_wxyz": [float(v) for v in self.quat_wxyz],
            "rgba": [float(v) for v in self.rgba],
        }


def describe(occluders: list[Occluder]) -> list[dict]:
    """JSON-able description of a list of occluders."""
    return [o.to_dict() for o in occluders]


def sample_occluders(
    rng: np.random.Generator, cam_pos_world_m: np.ndarray, target_world_m: np.ndarray
) -> list[Occluder]:
    """Random occluders between a camera and a target point (the tool's initial centre).

    Args:
        rng: numpy Generator (same state -> same occluders).
        cam_pos_world_m: (3,) camera position, m.
        target_world_m: (3,) point to occlude, m.

    Returns:
        1-2 occluders, each at a fraction OCCLUDER_DEPTH_FRACTION of the way from the camera to the target,
        offset sideways by up to OCCLUDER_LATERAL_SPREAD radii, size level uniform in [0, 1].
    """
    cam = np.asarray(cam_pos_world_m, dtype=np.float64)
    tgt = np.asarray(target_world_m, dtype=np.float64)
    ray = tgt - cam
    dist = float(np.linalg.norm(ray))
    if not np.isfinite(dist) or dist < 0.05:
        raise InputError(f"occluders: camera and target must be >= 5 cm apart, got {dist:.3f} m")
    ray /= dist
    e1 = np.cross(ray, [0.0, 0.0, 1.0] if abs(ray[2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(ray, e1)
    n = int(rng.integers(OCCLUDER_COUNT_RANGE[0], OCCLUDER_COUNT_RANGE[1] + 1))
    out = []
    for _ in range(n):
        kind = KINDS[int(rng.integers(len(KINDS)))]
        level = float(rng.random())
        r = OCCLUDER_RADIUS_RANGE_M[0] + level * (OCCLUDER_RADIUS_RANGE_M[1] - OCCLUDER_RADIUS_RANGE_M[0])
        frac = float(rng.uniform(*OCCLUDER_DEPTH_FRACTION))
        rho = OCCLUDER_LATERAL_SPREAD * r * np.sqrt(rng.random())
        phi = rng.uniform(0.0, 2.0 * np.pi)
        pos = cam + frac * dist * ray + rho * (np.cos(phi) * e1 + np.sin(phi) * e2)
        # keep the occluder's far side at least 3 cm in front of the target (clear of the hand and tool)
        max_along = dist - 0.03 - r
        along = float(np.dot(pos - cam, ray))
        if along > max_along:
            pos = pos + (max_along - along) * ray
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        quat = quat_wxyz_from_z_to(direction)
        if kind == "box":
            size = tuple(float(v) for v in r * rng.uniform(0.5, 1.0, size=3))
        elif kind == "cylinder":
            size = (float(r * rng.uniform(0.4, 0.8)), float(r * rng.uniform(0.8, 1.5)))
        else:
            size = (float(r),)
        grey = rng.uniform(0.15, 0.85)
        rgba = tuple(float(v) for v in np.clip(grey + rng.normal(0.0, 0.12, size=3), 0.0, 1.0)) + (1.0,)
        out.append(
            Occluder(kind, level, size, tuple(float(v) for v in pos), tuple(float(v) for v in quat), rgba)
        )
    return out


def add_occluders(spec, occluders: list[Occluder]) -> None:
    """Add static, non-colliding occluder geoms (group GROUP_OCCLUDER) to the world body of `spec`."""
    import mujoco

    types = {
        "box": mujoco.mjtGeom.mjGEOM_BOX,
        "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
        "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    }
    for i, o in enumerate(occluders):
        size = list(o.size_m) + [0.0] * (3 - len(o.size_m))
        spec.worldbody.add_geom(
            name=f"{C.OCCLUDER_PREFIX}{i}",
            type=types[o.kind],
            size=size,
            pos=list(o.pos_world_m),
            quat=list(o.quat_wxyz),
            rgba=list(o.rgba),
            contype=0,
            conaffinity=0,
            group=C.GROUP_OCCLUDER,
            mass=0.0,
            density=0.0,
        )
