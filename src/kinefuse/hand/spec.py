"""`HandSpec`: what the rest of KineFuse knows about a hand, built by `load_hand` from its URDF and sensing.

Joints are in finger-major order (fingers as `HandSpec.fingers` orders them, joints proximal to distal); this
is the joint order of every haptic tensor, episode array and model input. Nothing here assumes a number of
fingers or joints.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from kinefuse.errors import InputError
from kinefuse.hand.kinematics import KinematicTree

_SHAPE_KINDS = ("box", "sphere", "cylinder", "mesh")


@dataclass(frozen=True)
class FingerSpec:
    """One finger.

    Attributes:
        name: finger name (from the sensing layout, else the tip link name).
        joints: URDF names of its actuated revolute joints, proximal to distal.
        base_link: URDF name of the child link of its first joint.
        tip_link: URDF name of its tip link (carries the contact sensor when `contact`).
        tip_radius: fingertip radius (m).
        contact: whether the tip link has a binary contact sensor.
        ft_joints: its joints with 3-axis F/T.
        tip_centre_m: (x, y, z) fingertip centre in the tip link frame (m), e.g. the sphere centre.
    """

    name: str
    joints: tuple[str, ...]
    base_link: str
    tip_link: str
    tip_radius: float
    contact: bool = True
    ft_joints: tuple[str, ...] = ()
    tip_centre_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not self.name or not self.joints:
            raise InputError(f"finger {self.name!r}: needs a name and at least one joint")
        if not 0.0 < self.tip_radius < 1.0:
            raise InputError(f"finger {self.name!r}: tip radius {self.tip_radius} m is not in (0, 1)")
        unknown = set(self.ft_joints) - set(self.joints)
        if unknown:
            raise InputError(
                f"finger {self.name!r}: F/T joints {sorted(unknown)} are not joints of this finger"
            )
        if len(self.tip_centre_m) != 3 or not np.all(np.isfinite(self.tip_centre_m)):
            raise InputError(f"finger {self.name!r}: tip_centre_m must be 3 finite numbers")


@dataclass(frozen=True)
class CollisionShape:
    """One collision primitive of a link, as the URDF gives it.

    Attributes:
        link: URDF link name.
        kind: "box", "sphere", "cylinder" or "mesh".
        size: box (sx, sy, sz) m; sphere (r,); cylinder (r, length) m along local z; mesh (scale x, y, z).
        T_link_shape: 4x4 shape frame in the link frame.
        mesh_path: resolved mesh file for kind "mesh", else None.
    """

    link: str
    kind: str
    size: tuple[float, ...]
    T_link_shape: np.ndarray
    mesh_path: Path | None = None

    def __post_init__(self) -> None:
        if self.kind not in _SHAPE_KINDS:
            raise InputError(f"link {self.link!r}: unsupported collision geometry {self.kind!r}")
        n = {"box": 3, "sphere": 1, "cylinder": 2, "mesh": 3}[self.kind]
        if len(self.size) != n or not all(np.isfinite(s) and s > 0 for s in self.size):
            raise InputError(
                f"link {self.link!r}: {self.kind} collision needs {n} positive sizes, got {self.size}"
            )
        if self.T_link_shape.shape != (4, 4):
            raise InputError(f"link {self.link!r}: collision origin must be 4x4")

    def sample_surface(self, count: int, seed: int) -> np.ndarray:
        """Points on the shape's surface in the link frame.

        Args:
            count: number of points.
            seed: random seed.

        Returns:
            (count, 3) float64 m.
        """
        import trimesh

        if self.kind == "box":
            mesh = trimesh.creation.box(extents=self.size)
        elif self.kind == "sphere":
            mesh = trimesh.creation.icosphere(subdivisions=3, radius=self.size[0])
        elif self.kind == "cylinder":
            mesh = trimesh.creation.cylinder(radius=self.size[0], height=self.size[1], sections=32)
        else:
            from kinefuse.hand.mujoco_urdf import load_mesh

            mesh = load_mesh(self.mesh_path, f"collision mesh of {self.link!r}").copy()
            mesh.apply_scale(self.size)
        mesh.apply_transform(self.T_link_shape)
        points, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
        return np.asarray(points, dtype=np.float64)

    def area(self) -> float:
        """Surface area (m^2), for sharing sample points between shapes (meshes count as a 2 cm sphere)."""
        if self.kind == "box":
            x, y, z = self.size
            return 2.0 * (x * y + y * z + x * z)
        if self.kind == "sphere":
            return 4.0 * np.pi * self.size[0] ** 2
        if self.kind == "cylinder":
            r, h = self.size
            return 2.0 * np.pi * r * (r + h)
        return 4.0 * np.pi * 0.02**2


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class HandSpec:
    """A hand: fingers, joints, limits, sensing layout, finger-pair features and forward kinematics.

    Attributes:
        name: robot name from the URDF.
        urdf_path: the URDF file.
        palm_link: URDF name of the palm link; `fk` is in its frame.
        fingers: the fingers, in finger order.
        joint_names: (J,) actuated joints, finger-major, proximal to distal.
        lower: (J,) float64 lower joint limits (rad).
        upper: (J,) float64 upper joint limits (rad).
        ft_mask: (J,) bool, joints with 3-axis F/T.
        contact_mask: (J,) bool, the joint whose child link carries a fingertip contact sensor (the last joint
            above the tip link of a finger with contact).
        pair_features: (F, F, P) float32 finger-pair graph features (see `kinefuse.hand.features`).
        pair_feature_names: (P,) names of the pair features.
        kinematics: the kinematic tree, configuration in `joint_names` order.
        collision_shapes: the URDF collision primitives of all links.
        sensing_path: the sensing file used, or None when the layout was inferred.
        effort_limit: (J,) float64 N m, from the URDF.
        velocity_limit: (J,) float64 rad/s, from the URDF.
        mesh_files: ((`<mesh filename>` as the URDF writes it, resolved file), ...) of the hand's meshes
            (`package://` resolved, see `kinefuse.hand.packages`).
        package_path: the package search path the meshes were resolved on.
        n_fingers, n_joints, joints_per_finger, joint_finger (J,) int, joint_index_in_finger (J,) int:
            derived from `fingers`.
    """

    name: str
    urdf_path: Path
    palm_link: str
    fingers: tuple[FingerSpec, ...]
    joint_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    ft_mask: np.ndarray
    contact_mask: np.ndarray
    pair_features: np.ndarray
    pair_feature_names: tuple[str, ...]
    kinematics: KinematicTree
    collision_shapes: tuple[CollisionShape, ...] = ()
    sensing_path: Path | None = None
    effort_limit: np.ndarray | None = None
    velocity_limit: np.ndarray | None = None
    mesh_files: tuple[tuple[str, Path], ...] = ()
    package_path: tuple[str, ...] = ()
    n_fingers: int = field(init=False)
    n_joints: int = field(init=False)
    joints_per_finger: tuple[int, ...] = field(init=False)
    joint_finger: np.ndarray = field(init=False)
    joint_index_in_finger: np.ndarray = field(init=False)
    _points_cache: dict = field(init=False, repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        names = tuple(j for f in self.fingers for j in f.joints)
        if names != tuple(self.joint_names):
            raise InputError(
                f"{self.urdf_path}: joint_names must be the fingers' joints in finger-major order"
            )
        if len(set(names)) != len(names):
            raise InputError(f"{self.urdf_path}: a joint belongs to more than one finger")
        if tuple(self.kinematics.q_names) != names:
            raise InputError(f"{self.urdf_path}: kinematic tree configuration order differs from joint_names")
        J, F = len(names), len(self.fingers)
        for attr, dtype in (
            ("lower", np.float64),
            ("upper", np.float64),
            ("ft_mask", bool),
            ("contact_mask", bool),
        ):
            arr = np.asarray(getattr(self, attr))
            if arr.shape != (J,):
                raise InputError(f"{self.urdf_path}: {attr} must have shape ({J},), got {arr.shape}")
            object.__setattr__(self, attr, _readonly(arr.astype(dtype)))
        for attr in ("effort_limit", "velocity_limit"):
            arr = getattr(self, attr)
            arr = np.full(J, np.inf) if arr is None else np.asarray(arr, dtype=np.float64)
            if arr.shape != (J,):
                raise InputError(f"{self.urdf_path}: {attr} must have shape ({J},)")
            object.__setattr__(self, attr, _readonly(arr))
        if not (
            np.all(np.isfinite(self.lower))
            and np.all(np.isfinite(self.upper))
            and np.all(self.lower < self.upper)
        ):
            raise InputError(f"{self.urdf_path}: joint limits must be finite with lower < upper")
        pf = np.asarray(self.pair_features, dtype=np.float32)
        if pf.shape != (F, F, len(self.pair_feature_names)) or not np.all(np.isfinite(pf)):
            raise InputError(f"{self.urdf_path}: pair_features must be finite with shape (F, F, P)")
        object.__setattr__(self, "pair_features", _readonly(pf))
        object.__setattr__(self, "pair_feature_names", tuple(self.pair_feature_names))
        object.__setattr__(self, "n_fingers", F)
        object.__setattr__(self, "n_joints", J)
        object.__setattr__(self, "joints_per_finger", tuple(len(f.joints) for f in self.fingers))
        object.__setattr__(
            self, "joint_finger", _readonly(np.repeat(np.arange(F), self.joints_per_finger).astype(np.int64))
        )
        object.__setattr__(
            self,
            "joint_index_in_finger",
            _readonly(np.concatenate([np.arange(n) for n in self.joints_per_finger]).astype(np.int64)),
        )
        link_names = set(self.kinematics.links)
        for f in self.fingers:
            for link in (f.base_link, f.tip_link):
                if link not in link_names:
                    raise InputError(f"{self.urdf_path}: finger {f.name!r} names unknown link {link!r}")

    # ----------------------------------------------------------------------------------------------- queries
    @property
    def link_names(self) -> tuple[str, ...]:
        """All URDF links, parents before children (the keys of `fk`)."""
        return self.kinematics.links

    @property
    def finger_names(self) -> tuple[str, ...]:
        """Finger names in finger order."""
        return tuple(f.name for f in self.fingers)

    @property
    def q_mid(self) -> np.ndarray:
        """(J,) float64 mid-range configuration (rad)."""
        return 0.5 * (self.lower + self.upper)

    def finger_slices(self) -> tuple[slice, ...]:
        """Per finger, the slice of its joints in `joint_names`."""
        ends = np.cumsum(self.joints_per_finger)
        return tuple(slice(int(e - n), int(e)) for e, n in zip(ends, self.joints_per_finger, strict=True))

    def clip(self, q: np.ndarray) -> np.ndarray:
        """Clip ...xJ joint angles (rad) to the limits."""
        return np.clip(q, self.lower, self.upper)

    def sample_q(self, n: int, seed: int) -> np.ndarray:
        """(n, J) float64 joint angles uniform within the limits (rad)."""
        rng = np.random.default_rng(seed)
        return rng.uniform(self.lower, self.upper, size=(n, self.n_joints))

    # -------------------------------------------------------------------------------------------- kinematics
    def fk(self, q: np.ndarray | torch.Tensor) -> dict[str, np.ndarray | torch.Tensor]:
        """Link poses in the palm frame.

        Args:
            q: ...xJ joint angles (rad) in `joint_names` order; numpy (-> float64) or torch (dtype kept).

        Returns:
            {link name: ...x4x4 `T_palm_link`} for every link of the URDF.

        Raises:
            InputError: q has the wrong last dimension or is not finite.
        """
        poses = self.kinematics.fk(q)
        return {name: poses[..., i, :, :] for i, name in enumerate(self.kinematics.links)}

    def tip_positions(self, q: np.ndarray | torch.Tensor, fast: bool = False) -> np.ndarray | torch.Tensor:
        """Fingertip centres in the palm frame.

        Args:
            q: ...xJ joint angles (rad).
            fast: numpy kinematics (`KinematicTree.fk_numpy`: within an ulp, ~15x faster for one
                configuration): the tracker's, every update. Numpy float64 output.

        Returns:
            ...xFx3 (m), fingers in finger order.
        """
        poses = self.kinematics.fk_numpy(q) if fast else self.kinematics.fk(q)
        links = list(self.kinematics.links)
        idx = [links.index(f.tip_link) for f in self.fingers]
        centres = np.array([f.tip_centre_m for f in self.fingers], dtype=np.float64)
        T = poses[..., idx, :, :]
        if isinstance(T, torch.Tensor):
            c = torch.as_tensor(centres, dtype=T.dtype, device=T.device)
        else:
            c = centres
        return (T[..., :3, :3] @ c[..., None])[..., 0] + T[..., :3, 3]

    def collision_point_links(self, n_points: int = 1024, seed: int = 0) -> tuple[str, ...]:
        """(N,) link name of each point of `collision_points` (same arguments)."""
        return tuple(self.kinematics.links[i] for i in self._collision_samples(n_points, seed)[0])

    def collision_points(
        self, q: np.ndarray | torch.Tensor, n_points: int = 1024, seed: int = 0
    ) -> np.ndarray | torch.Tensor:
        """Points on the hand's collision geometry in the palm frame, for penetration losses.

        The points are sampled once per (n_points, seed) on the surfaces of the links' URDF collision shapes
        (shared by area, at least 4 per shape) and moved with the links.

        Args:
            q: ...xJ joint angles (rad).
            n_points: total number of points N.
            seed: sampling seed.

        Returns:
            ...xNx3 (m); numpy float64 for numpy input, torch with q's dtype for torch input.
        """
        link_idx, pts = self._collision_samples(n_points, seed)
        poses = self.kinematics.fk(q)
        T = poses[..., np.array(link_idx), :, :]  # a writable copy: torch refuses read-only index arrays
        p = torch.tensor(pts, dtype=T.dtype, device=T.device) if isinstance(T, torch.Tensor) else pts
        return (T[..., :3, :3] @ p[..., None])[..., 0] + T[..., :3, 3]

    def _collision_samples(self, n_points: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
        key = (int(n_points), int(seed))
        if key in self._points_cache:
            return self._points_cache[key]
        if not self.collision_shapes:
            raise InputError(f"{self.urdf_path}: the hand has no collision geometry to sample")
        shapes = self.collision_shapes
        if isinstance(n_points, bool) or int(n_points) < 4 * len(shapes):
            raise InputError(
                f"n_points: need at least {4 * len(shapes)} (4 per collision shape), got {n_points}"
            )
        areas = np.array([s.area() for s in shapes])
        counts = 4 + np.floor((n_points - 4 * len(shapes)) * areas / areas.sum()).astype(int)
        counts[np.argmax(areas)] += n_points - counts.sum()
        links = list(self.kinematics.links)
        rng = np.random.default_rng(seed)
        idx, pts = [], []
        for shape, count in zip(shapes, counts, strict=True):
            pts.append(shape.sample_surface(int(count), seed=int(rng.integers(2**31))))
            idx.append(np.full(int(count), links.index(shape.link)))
        result = (np.concatenate(idx), np.concatenate(pts))
        result[0].setflags(write=False)
        result[1].setflags(write=False)
        self._points_cache[key] = result
        return result

    # ------------------------------------------------------------------------------------------------ export
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description (what `kinefuse hand --json` prints)."""
        return {
            "name": self.name,
            "urdf": str(self.urdf_path),
            "sensing": None if self.sensing_path is None else str(self.sensing_path),
            "palm_link": self.palm_link,
            "n_fingers": self.n_fingers,
            "n_joints": self.n_joints,
            "fingers": [
                {
                    "name": f.name,
                    "base_link": f.base_link,
                    "tip_link": f.tip_link,
                    "tip_radius_m": f.tip_radius,
                    "contact": f.contact,
                    "ft_joints": list(f.ft_joints),
                    "joints": [
                        {
                            "name": j,
                            "index": self.joint_names.index(j),
                            "lower_rad": float(self.lower[self.joint_names.index(j)]),
                            "upper_rad": float(self.upper[self.joint_names.index(j)]),
                            "ft": bool(self.ft_mask[self.joint_names.index(j)]),
                            "contact": bool(self.contact_mask[self.joint_names.index(j)]),
                        }
                        for j in f.joints
                    ],
                }
                for f in self.fingers
            ],
            "ft_joints": [j for j, m in zip(self.joint_names, self.ft_mask, strict=True) if m],
            "contact_joints": [j for j, m in zip(self.joint_names, self.contact_mask, strict=True) if m],
            "pair_feature_names": list(self.pair_feature_names),
            "pair_features": self.pair_features.astype(float).round(6).tolist(),
        }
