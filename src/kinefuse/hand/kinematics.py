"""Batched forward kinematics of a URDF tree parsed by yourdfpy.

yourdfpy parses the URDF (joint origins, axes, limits, mimic) and is the reference; its scene graph does one
configuration at a time (about 1 ms for our hand), so `KinematicTree.fk` composes the same joint transforms
for any leading batch dimensions at once. tests/hand checks it against yourdfpy's own forward kinematics and
MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from kinefuse.errors import InputError


@dataclass(frozen=True, eq=False)
class KinematicTree:
    """A URDF link tree with revolute and fixed joints, links in topological order (root first).

    Attributes:
        links: link names, parents before children.
        parent: (L,) int index of each link's parent in `links`, -1 for the root.
        joint: name of the joint from the parent to each link ("" for the root).
        T_parent_joint: (L, 4, 4) float64 joint origin in the parent link frame (identity for the root).
        axis: (L, 3) float64 unit joint axis in the joint (child link) frame; zero for fixed joints.
        q_index: (L,) int index into the configuration vector driving each link's joint, -1 for fixed joints.
        multiplier: (L,) float64; joint angle = multiplier * q[q_index] + offset (1 and 0 except for mimic).
        offset: (L,) float64 rad.
        q_names: names of the configuration entries (actuated revolute joints) that `q_index` refers to.
        q_link: (Q,) int index of the link each configuration entry's own joint leads to.
        palm: index of the link whose frame `fk` expresses poses in.
    """

    links: tuple[str, ...]
    parent: np.ndarray
    joint: tuple[str, ...]
    T_parent_joint: np.ndarray
    axis: np.ndarray
    q_index: np.ndarray
    multiplier: np.ndarray
    offset: np.ndarray
    q_names: tuple[str, ...]
    q_link: np.ndarray
    palm: int

    def __post_init__(self) -> None:
        n = len(self.links)
        shapes = {
            "parent": (self.parent, (n,)),
            "T_parent_joint": (self.T_parent_joint, (n, 4, 4)),
            "axis": (self.axis, (n, 3)),
            "q_index": (self.q_index, (n,)),
            "multiplier": (self.multiplier, (n,)),
            "offset": (self.offset, (n,)),
        }
        for name, (arr, shape) in shapes.items():
            if not isinstance(arr, np.ndarray) or arr.shape != shape:
                raise ValueError(f"KinematicTree.{name}: expected shape {shape}")
        if len(self.joint) != n or not 0 <= self.palm < n:
            raise ValueError("KinematicTree: joint names or palm index inconsistent with links")
        if any(p >= i for i, p in enumerate(self.parent)):
            raise ValueError("KinematicTree: links must be in topological order")
        if self.q_index.max(initial=-1) >= len(self.q_names) or self.q_link.shape != (len(self.q_names),):
            raise ValueError("KinematicTree: q_index or q_link inconsistent with q_names")
        if any(self.q_index[link] != k for k, link in enumerate(self.q_link)):
            raise ValueError("KinematicTree: q_link must point at the link driven by each entry")
        for arr in (
            self.q_link,
            self.parent,
            self.T_parent_joint,
            self.axis,
            self.q_index,
            self.multiplier,
            self.offset,
        ):
            arr.setflags(write=False)

    @property
    def n_q(self) -> int:
        """Number of configuration entries."""
        return len(self.q_names)

    def fk(self, q: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
        """Poses of all links in the palm frame.

        Args:
            q: ...xQ joint angles (rad) in `q_names` order; numpy, or torch (dtype, device, gradients kept).

        Returns:
            ...xLx4x4 `T_palm_link` for every link in `links` order; numpy float64 for numpy input.

        Raises:
            InputError: wrong last dimension or non-finite angles.
        """
        is_numpy = not isinstance(q, torch.Tensor)
        qt = torch.from_numpy(np.array(q, dtype=np.float64)) if is_numpy else q
        if not qt.is_floating_point():
            qt = qt.to(torch.float64)
        if qt.ndim == 0 or qt.shape[-1] != self.n_q:
            raise InputError(f"q: expected shape ...x{self.n_q}, got {tuple(qt.shape)}")
        if not bool(torch.isfinite(qt).all()):
            raise InputError("q: joint angles must be finite")
        batch = qt.shape[:-1]
        qf = qt.reshape(-1, self.n_q)
        kw = {"dtype": qf.dtype, "device": qf.device}
        origins = torch.tensor(self.T_parent_joint, **kw)
        axes = torch.tensor(self.axis, **kw)
        eye = torch.eye(3, **kw)
        poses: list[torch.Tensor] = []
        for i in range(len(self.links)):
            p = int(self.parent[i])
            T = origins[i].expand(qf.shape[0], 4, 4)
            if self.q_index[i] >= 0:
                angle = qf[:, int(self.q_index[i])] * float(self.multiplier[i]) + float(self.offset[i])
                T = T @ _rotation_about(axes[i], angle, eye)
            poses.append(T if p < 0 else poses[p] @ T)
        out = torch.stack(poses, dim=1)
        if self.palm != 0:
            out = _inverse_rigid(out[:, self.palm : self.palm + 1]) @ out
        out = out.reshape(*batch, len(self.links), 4, 4)
        return out.numpy() if is_numpy else out

    def fk_numpy(self, q: np.ndarray) -> np.ndarray:
        """`fk` computed in numpy: the same formulas in float64, within an ulp of `fk` but not bit-identical
        to it (another matrix-product order), and ~15x faster for one configuration (0.16 ms against 2.6 ms
        for our hand on the 2-core machine: every joint's rotation in one vectorised step, then only the
        chain of 4x4 products per link). For the tracker's fingertips every update; the simulator keeps `fk`,
        so that datasets stay bit-identical."""
        q = np.array(q, dtype=np.float64)
        if q.ndim == 0 or q.shape[-1] != self.n_q:
            raise InputError(f"q: expected shape ...x{self.n_q}, got {q.shape}")
        if not np.isfinite(q).all():
            raise InputError("q: joint angles must be finite")
        batch = q.shape[:-1]
        qf = q.reshape(-1, self.n_q)
        b, n = qf.shape[0], len(self.links)
        driven = np.flatnonzero(self.q_index >= 0)
        angle = qf[:, self.q_index[driven]] * self.multiplier[driven] + self.offset[driven]
        joints = np.array(np.broadcast_to(self.T_parent_joint, (b, n, 4, 4)))
        joints[:, driven] = self.T_parent_joint[driven] @ _rotations_about_np(self.axis[driven], angle)
        out = np.empty((b, n, 4, 4))
        for i, p in enumerate(self.parent.tolist()):
            out[:, i] = joints[:, i] if p < 0 else out[:, p] @ joints[:, i]
        if self.palm != 0:
            out = _inverse_rigid_np(out[:, self.palm : self.palm + 1]) @ out
        return out.reshape(*batch, n, 4, 4)


def _rotation_about(axis: torch.Tensor, angle: torch.Tensor, eye: torch.Tensor) -> torch.Tensor:
    """Homogeneous rotations about a unit axis (Rodrigues).

    Args:
        axis: (3,) unit axis.
        angle: (B,) rad.
        eye: (3, 3) identity of the right dtype and device.

    Returns:
        Bx4x4.
    """
    x, y, z = axis
    zero = torch.zeros((), dtype=axis.dtype, device=axis.device)
    K = torch.stack([torch.stack([zero, -z, y]), torch.stack([z, zero, -x]), torch.stack([-y, x, zero])])
    s, c = torch.sin(angle)[:, None, None], torch.cos(angle)[:, None, None]
    R = eye + s * K + (1.0 - c) * (K @ K)
    T = torch.zeros(angle.shape[0], 4, 4, dtype=angle.dtype, device=angle.device)
    T[:, :3, :3] = R
    T[:, 3, 3] = 1.0
    return T


def _inverse_rigid(T: torch.Tensor) -> torch.Tensor:
    """Inverse of rigid transforms ...x4x4."""
    R = T[..., :3, :3].transpose(-1, -2)
    out = torch.zeros_like(T)
    out[..., :3, :3] = R
    out[..., :3, 3] = -(R @ T[..., :3, 3:4])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def _rotations_about_np(axes: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """`_rotation_about` in numpy for several joints at once: BxDx4x4 rotations about the unit axes (D,3)
    by the angles (B,D) rad (Rodrigues)."""
    x, y, z = axes.T
    o = np.zeros_like(x)
    K = np.stack([np.stack([o, -z, y], -1), np.stack([z, o, -x], -1), np.stack([-y, x, o], -1)], -2)
    s, c = np.sin(angles)[..., None, None], np.cos(angles)[..., None, None]
    T = np.zeros((*angles.shape, 4, 4))
    T[..., :3, :3] = np.eye(3) + s * K + (1.0 - c) * (K @ K)
    T[..., 3, 3] = 1.0
    return T


def _inverse_rigid_np(T: np.ndarray) -> np.ndarray:
    """`_inverse_rigid` in numpy."""
    R = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = R
    out[..., :3, 3] = -(R @ T[..., :3, 3:4])[..., 0]
    out[..., 3, 3] = 1.0
    return out
