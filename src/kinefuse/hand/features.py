"""Finger-pair graph features from the URDF, for the Graphormer spatial bias of the KineFuse encoder.

For every ordered finger pair (i, j) the features are computed from the kinematic tree and the geometry only
(never from finger names); docs/hand.md explains each one:

- `self`: 1 if i == j.
- `hop_distance`: number of tree edges between the two fingers' base links (the child link of each finger's
  first actuated joint) in the undirected link tree; 2 for two fingers mounted on the same palm link.
- `opposition`: minus the cosine between the fingers' closing directions, in [-1, 1]; +1 for fingers that
  close toward each other (thumb and finger), -1 for parallel fingers (and for i == j).
- `adjacent`: 1 if the base of j is a nearest neighbour of the base of i on the palm or vice versa (ties
  within 0.1 % count), 0 otherwise and on the diagonal.
- `base_distance_m`: distance between the base joint origins at the mid configuration (m).
- `tip_distance_mid_m`: distance between the fingertip centres at the mid configuration (m).

The closing direction of a finger is the unit displacement of its fingertip when its flexion joints go from
the limit nearer zero to the farther limit, the other joints held at mid-range. Flexion joints are the
finger's joints whose axis (palm frame, mid configuration) is parallel to the axis of its most distal joint.
"""

from __future__ import annotations

from collections.abc import Sequence

import networkx as nx
import numpy as np

from kinefuse.errors import InputError
from kinefuse.hand.kinematics import KinematicTree

PAIR_FEATURE_NAMES: tuple[str, ...] = (
    "self",
    "hop_distance",
    "opposition",
    "adjacent",
    "base_distance_m",
    "tip_distance_mid_m",
)
_PARALLEL_COS = 0.99  # |cos| above which two joint axes count as parallel
_TIE_REL = 1e-3  # relative tolerance for nearest-neighbour ties


def finger_pair_features(
    tree: KinematicTree,
    finger_joints: Sequence[Sequence[int]],
    base_links: Sequence[int],
    tip_links: Sequence[int],
    tip_centres_m: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    finger_names: Sequence[str],
) -> np.ndarray:
    """Finger-pair features (names in `PAIR_FEATURE_NAMES`).

    Args:
        tree: the hand's kinematic tree; configuration entries in `tree.q_names` order.
        finger_joints: per finger, its configuration indices, proximal to distal.
        base_links: per finger, the index in `tree.links` of its base link.
        tip_links: per finger, the index in `tree.links` of its tip link.
        tip_centres_m: (F, 3) fingertip centre in the tip link frame (m).
        lower: (Q,) lower joint limits (rad).
        upper: (Q,) upper joint limits (rad).
        finger_names: per finger, its name (for error messages).

    Returns:
        (F, F, P) float32.

    Raises:
        InputError: a finger whose fingertip does not move over its flexion range.
    """
    n = len(finger_joints)
    mid = 0.5 * (lower + upper)
    poses_mid = tree.fk(mid)
    tips_mid = _tips(poses_mid, tip_links, tip_centres_m)
    closing = np.zeros((n, 3))
    for f, joints in enumerate(finger_joints):
        flex = _flexion_joints(tree, poses_mid, joints)
        q_open, q_closed = mid.copy(), mid.copy()
        near_zero_is_lower = np.abs(lower[flex]) <= np.abs(upper[flex])
        q_open[flex] = np.where(near_zero_is_lower, lower[flex], upper[flex])
        q_closed[flex] = np.where(near_zero_is_lower, upper[flex], lower[flex])
        both = tree.fk(np.stack([q_open, q_closed]))
        tips = _tips(both, [tip_links[f]], tip_centres_m[f : f + 1])[:, 0]
        d = tips[1] - tips[0]
        norm = float(np.linalg.norm(d))
        if norm < 1e-6:
            raise InputError(
                f"finger {finger_names[f]!r}: its fingertip centre does not move over its flexion range "
                "(tip on a joint axis?)"
            )
        closing[f] = d / norm

    bases = poses_mid[[int(tree.q_link[fj[0]]) for fj in finger_joints], :3, 3]
    base_dist = np.linalg.norm(bases[:, None] - bases[None], axis=-1)
    tip_dist = np.linalg.norm(tips_mid[:, None] - tips_mid[None], axis=-1)

    graph = nx.Graph()
    graph.add_nodes_from(range(len(tree.links)))
    graph.add_edges_from((i, int(p)) for i, p in enumerate(tree.parent) if p >= 0)
    hops = np.array(
        [[nx.shortest_path_length(graph, base_links[i], base_links[j]) for j in range(n)] for i in range(n)],
        dtype=np.float64,
    )

    adjacent = np.zeros((n, n))
    if n > 1:
        off = base_dist + np.diag(np.full(n, np.inf))
        nearest = off.min(axis=1)
        is_nn = off <= nearest[:, None] * (1.0 + _TIE_REL) + 1e-9
        adjacent = (is_nn | is_nn.T).astype(np.float64)

    feats = np.stack(
        [np.eye(n), hops, -(closing @ closing.T), adjacent, base_dist, tip_dist],
        axis=-1,
    )
    return feats.astype(np.float32)


def _tips(poses: np.ndarray, tip_links: Sequence[int], centres: np.ndarray) -> np.ndarray:
    """Fingertip centres ...xFx3 in the palm frame from link poses ...xLx4x4."""
    T = poses[..., list(tip_links), :, :]
    return (T[..., :3, :3] @ centres[..., None])[..., 0] + T[..., :3, 3]


def _flexion_joints(tree: KinematicTree, poses: np.ndarray, joints: Sequence[int]) -> list[int]:
    """Configuration indices of a finger's joints parallel to its most distal joint."""
    axes = []
    for j in joints:
        link = int(tree.q_link[j])
        axes.append(poses[link, :3, :3] @ tree.axis[link])
    distal = axes[-1]
    return [j for j, a in zip(joints, axes, strict=True) if abs(float(a @ distal)) >= _PARALLEL_COS]
