"""`load_hand`: a `HandSpec` from any URDF (parsed by yourdfpy) and its sensing layout.

Fingers come from the kinematic tree, not from names: with a sensing file, each declared tip link defines a
finger (the chain from the palm to it); without one, each leaf link below the palm does (leaves whose actuated
joints are a subset of another leaf's are the same finger). A finger's joints are the actuated revolute joints
on its chain, proximal to distal; fixed joints are skipped, mimic joints follow their source.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

import networkx as nx
import numpy as np
import yourdfpy

from kinefuse.errors import InputError
from kinefuse.hand.constants import KINEFUSE_HAND_URDF, SENSING_SUFFIX
from kinefuse.hand.features import PAIR_FEATURE_NAMES, finger_pair_features
from kinefuse.hand.kinematics import KinematicTree
from kinefuse.hand.sensing import FingerSensing, SensingLayout, load_sensing
from kinefuse.hand.spec import CollisionShape, FingerSpec, HandSpec

_SUPPORTED_JOINTS = ("revolute", "fixed")


def default_sensing_path(urdf: str | Path) -> Path:
    """The sensing file looked for next to a URDF: `<stem>.sensing.json`."""
    urdf = Path(urdf)
    return urdf.with_name(urdf.stem + SENSING_SUFFIX)


def load_hand(urdf: str | Path | None = None, sensing: str | Path | None = None) -> HandSpec:
    """Build the HandSpec of a hand.

    Args:
        urdf: the URDF file; None for the KineFuse hand (`hand/assets/kinefuse_hand.urdf`).
        sensing: the sensing layout (schema in `kinefuse.hand.sensing`); None for `<urdf stem>.sensing.json`
            next to the URDF, or, when there is none, an inferred layout: one finger per leaf link, a contact
            sensor on every tip, no F/T.

    Returns:
        The HandSpec.

    Raises:
        InputError: missing or malformed file, no revolute joints, unsupported joint types, a chain without a
            declared tip link, or a sensing layout naming links or joints the URDF does not have.
    """
    path = Path(KINEFUSE_HAND_URDF if urdf is None else urdf)
    model = _read_urdf(path)
    if sensing is None:
        candidate = default_sensing_path(path)
        layout = load_sensing(candidate) if candidate.is_file() else None
    else:
        layout = load_sensing(sensing)
    return _build(path, model, layout)


def _read_urdf(path: Path) -> yourdfpy.URDF:
    """Parse with yourdfpy after checking the file exists and is XML with a <robot> root."""
    if not path.is_file():
        raise InputError(f"{path}: URDF file not found")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise InputError(f"{path}: not an XML file ({exc})") from None
    if root.tag != "robot":
        raise InputError(f"{path}: root element is <{root.tag}>, expected <robot>")
    logger = logging.getLogger("yourdfpy")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        return yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False)
    except Exception as exc:  # yourdfpy raises assorted types on malformed content
        msg = " ".join(str(exc).split())
        raise InputError(f"{path}: cannot read URDF ({type(exc).__name__}: {msg})") from None
    finally:
        logger.setLevel(level)


def _build(path: Path, model: yourdfpy.URDF, layout: SensingLayout | None) -> HandSpec:
    """Check the tree, find the fingers, and assemble the HandSpec."""
    robot = model.robot
    where_s = layout.path if layout is not None and layout.path is not None else "sensing layout"
    link_order = [link.name for link in robot.links]
    if len(set(link_order)) != len(link_order):
        raise InputError(f"{path}: link names are not unique")
    joint_by_name = {j.name: j for j in robot.joints}
    if len(joint_by_name) != len(robot.joints):
        raise InputError(f"{path}: joint names are not unique")

    tree = nx.DiGraph()
    tree.add_nodes_from(link_order)
    for j in robot.joints:
        for end in (j.parent, j.child):
            if end not in tree:
                raise InputError(f"{path}: joint {j.name!r} refers to unknown link {end!r}")
        if j.type not in _SUPPORTED_JOINTS:
            raise InputError(
                f"{path}: joint {j.name!r} has type {j.type!r}; only revolute and fixed are supported"
            )
        tree.add_edge(j.parent, j.child, joint=j.name)
    if not link_order:
        raise InputError(f"{path}: the URDF has no links")
    if not nx.is_arborescence(tree):
        raise InputError(f"{path}: links and joints do not form a tree with a single root")
    root = next(n for n in link_order if tree.in_degree(n) == 0)

    revolute = [j for j in robot.joints if j.type == "revolute"]
    actuated = [j for j in revolute if j.mimic is None]
    if not actuated:
        raise InputError(f"{path}: no revolute joints (a hand needs at least one actuated revolute joint)")
    for j in revolute:
        lim = j.limit
        if lim is None or lim.lower is None or lim.upper is None:
            raise InputError(f"{path}: revolute joint {j.name!r} has no <limit lower upper>")
        if not (np.isfinite(lim.lower) and np.isfinite(lim.upper) and lim.lower < lim.upper):
            raise InputError(f"{path}: joint {j.name!r} limits [{lim.lower}, {lim.upper}] need lower < upper")
        axis = np.asarray(j.axis, dtype=np.float64)
        if axis.shape != (3,) or not np.isfinite(axis).all() or np.linalg.norm(axis) < 1e-9:
            raise InputError(f"{path}: joint {j.name!r} has a zero or invalid axis")
        if j.mimic is not None:
            src = joint_by_name.get(j.mimic.joint)
            if src is None or src.type != "revolute" or src.mimic is not None:
                raise InputError(
                    f"{path}: joint {j.name!r} mimics {j.mimic.joint!r}, not an actuated revolute joint"
                )

    palm = layout.palm_link if layout is not None and layout.palm_link is not None else root
    if palm not in tree:
        raise InputError(f"{where_s}: palm_link {palm!r} is not a link of {path}")
    below_palm = nx.descendants(tree, palm) | {palm}
    for j in actuated:
        if j.child not in below_palm:
            raise InputError(f"{path}: joint {j.name!r} is not below the palm link {palm!r}")
    actuated_names = {j.name for j in actuated}

    def chain_joints(tip: str) -> list[str]:
        nodes = nx.shortest_path(tree, palm, tip)
        return [tree.edges[u, v]["joint"] for u, v in zip(nodes[:-1], nodes[1:], strict=True)]

    leaves = [n for n in link_order if n in below_palm and tree.out_degree(n) == 0 and n != palm]
    if layout is None:
        layout = _infer_layout(leaves, chain_joints, actuated_names, [j.name for j in robot.joints])
        where_s = "inferred sensing layout"
    fingers_in = layout.fingers

    finger_specs: list[FingerSpec] = []
    owner: dict[str, str] = {}
    for fs in fingers_in:
        if fs.tip_link not in tree:
            raise InputError(
                f"{where_s}: finger {fs.name!r} tip_link {fs.tip_link!r} is not a link of {path}"
            )
        if fs.tip_link not in below_palm or fs.tip_link == palm:
            raise InputError(
                f"{where_s}: finger {fs.name!r} tip_link {fs.tip_link!r} is not below palm {palm!r}"
            )
        chain = chain_joints(fs.tip_link)
        joints = tuple(j for j in chain if j in actuated_names)
        if not joints:
            raise InputError(
                f"{where_s}: finger {fs.name!r} has no revolute joint between {palm!r} and its tip"
            )
        for j in joints:
            if j in owner:
                raise InputError(
                    f"{where_s}: joint {j!r} is on both finger {owner[j]!r} and finger {fs.name!r}"
                )
            owner[j] = fs.name
        for j in fs.ft_joints:
            if j not in joint_by_name:
                raise InputError(f"{where_s}: finger {fs.name!r} F/T joint {j!r} does not exist in {path}")
            if j not in joints:
                raise InputError(f"{where_s}: F/T joint {j!r} is not an actuated joint of finger {fs.name!r}")
        radius, centre = _tip_geometry(path, where_s, model, fs)
        finger_specs.append(
            FingerSpec(
                name=fs.name,
                joints=joints,
                base_link=joint_by_name[joints[0]].child,
                tip_link=fs.tip_link,
                tip_radius=radius,
                contact=fs.contact,
                ft_joints=tuple(j for j in joints if j in fs.ft_joints),
                tip_centre_m=centre,
            )
        )
    for leaf in leaves:
        missing = [j for j in chain_joints(leaf) if j in actuated_names and j not in owner]
        if missing:
            raise InputError(
                f"{where_s}: the chain to leaf link {leaf!r} (joints {missing}) has no tip link: "
                f"declare a finger with a tip link on it"
            )

    joint_names = tuple(j for f in finger_specs for j in f.joints)
    q_col = {name: k for k, name in enumerate(joint_names)}
    kin = _kinematic_tree(model, tree, root, palm, q_col)
    lower = np.array([joint_by_name[j].limit.lower for j in joint_names], dtype=np.float64)
    upper = np.array([joint_by_name[j].limit.upper for j in joint_names], dtype=np.float64)
    effort = np.array([_limit_value(joint_by_name[j].limit.effort) for j in joint_names])
    velocity = np.array([_limit_value(joint_by_name[j].limit.velocity) for j in joint_names])
    ft_mask = np.array([j in f.ft_joints for f in finger_specs for j in f.joints])
    contact_mask = np.zeros(len(joint_names), dtype=bool)
    for f in finger_specs:
        if f.contact:
            contact_mask[q_col[f.joints[-1]]] = True

    links = list(kin.links)
    features = finger_pair_features(
        kin,
        finger_joints=[[q_col[j] for j in f.joints] for f in finger_specs],
        base_links=[links.index(f.base_link) for f in finger_specs],
        tip_links=[links.index(f.tip_link) for f in finger_specs],
        tip_centres_m=np.array([f.tip_centre_m for f in finger_specs]),
        lower=lower,
        upper=upper,
        finger_names=[f.name for f in finger_specs],
    )
    return HandSpec(
        name=robot.name or path.stem,
        urdf_path=path,
        palm_link=palm,
        fingers=tuple(finger_specs),
        joint_names=joint_names,
        lower=lower,
        upper=upper,
        ft_mask=ft_mask,
        contact_mask=contact_mask,
        pair_features=features,
        pair_feature_names=PAIR_FEATURE_NAMES,
        kinematics=kin,
        collision_shapes=_collision_shapes(path, model),
        sensing_path=layout.path,
        effort_limit=effort,
        velocity_limit=velocity,
    )


def _limit_value(x: float | None) -> float:
    return float("inf") if x is None or not np.isfinite(x) or x <= 0 else float(x)


def _infer_layout(
    leaves: list[str],
    chain_joints: Callable[[str], list[str]],
    actuated_names: set[str],
    joint_order: list[str],
) -> SensingLayout:
    """One finger per leaf below the palm; leaves with a subset of another leaf's joints are dropped."""
    chains = [(leaf, [j for j in chain_joints(leaf) if j in actuated_names]) for leaf in leaves]
    chains = [(leaf, js) for leaf, js in chains if js]
    kept: list[tuple[str, list[str]]] = []
    for k, (leaf, js) in enumerate(chains):
        dominated = any(
            (set(js) < set(other) or (set(js) == set(other) and m < k))
            for m, (_, other) in enumerate(chains)
            if m != k
        )
        if not dominated:
            kept.append((leaf, js))
    kept.sort(key=lambda item: joint_order.index(item[1][0]))
    return SensingLayout(
        fingers=tuple(FingerSensing(name=leaf, tip_link=leaf, contact=True) for leaf, _ in kept),
        palm_link=None,
        hand=None,
        path=None,
    )


def _tip_geometry(
    path: Path, where_s: object, model: yourdfpy.URDF, fs: FingerSensing
) -> tuple[float, tuple]:
    """Fingertip radius (m) and centre in the tip link frame, from the tip link's largest sphere collision."""
    spheres = [
        (c.geometry.sphere.radius, c.origin)
        for c in model.link_map[fs.tip_link].collisions
        if c.geometry is not None and c.geometry.sphere is not None
    ]
    if spheres:
        radius, origin = max(spheres, key=lambda s: s[0])
        centre = tuple(float(x) for x in (np.eye(4) if origin is None else origin)[:3, 3])
    else:
        radius, centre = None, (0.0, 0.0, 0.0)
    if fs.tip_radius_m is not None:
        radius = float(fs.tip_radius_m)
    if radius is None:
        raise InputError(
            f"{where_s}: tip link {fs.tip_link!r} of {path} has no sphere collision; give tip_radius_m for it"
        )
    return float(radius), centre


def _kinematic_tree(
    model: yourdfpy.URDF, tree: nx.DiGraph, root: str, palm: str, q_col: dict
) -> KinematicTree:
    links = list(nx.dfs_preorder_nodes(tree, root))
    index = {name: i for i, name in enumerate(links)}
    n = len(links)
    parent = np.full(n, -1, dtype=np.int64)
    joint = [""] * n
    origin = np.tile(np.eye(4), (n, 1, 1))
    axis = np.zeros((n, 3))
    q_index = np.full(n, -1, dtype=np.int64)
    mult = np.ones(n)
    offset = np.zeros(n)
    q_link = np.zeros(len(q_col), dtype=np.int64)
    for u, v, data in tree.edges(data=True):
        j = model.joint_map[data["joint"]]
        i = index[v]
        parent[i] = index[u]
        joint[i] = j.name
        if j.origin is not None:
            origin[i] = j.origin
        if j.type == "revolute":
            a = np.asarray(j.axis, dtype=np.float64)
            axis[i] = a / np.linalg.norm(a)
            if j.mimic is None:
                q_index[i] = q_col[j.name]
                q_link[q_col[j.name]] = i
            else:
                q_index[i] = q_col[j.mimic.joint]
                mult[i] = j.mimic.multiplier
                offset[i] = j.mimic.offset
    return KinematicTree(
        links=tuple(links),
        parent=parent,
        joint=tuple(joint),
        T_parent_joint=origin,
        axis=axis,
        q_index=q_index,
        multiplier=mult,
        offset=offset,
        q_names=tuple(q_col),
        q_link=q_link,
        palm=index[palm],
    )


def _collision_shapes(path: Path, model: yourdfpy.URDF) -> tuple[CollisionShape, ...]:
    """All links' URDF collision primitives; mesh files are resolved next to the URDF but read only on use."""
    shapes = []
    for link in model.robot.links:
        for c in link.collisions:
            g = c.geometry
            T = np.eye(4) if c.origin is None else np.asarray(c.origin, dtype=np.float64)
            if g is None:
                continue
            if g.box is not None:
                shapes.append(CollisionShape(link.name, "box", tuple(float(s) for s in g.box.size), T))
            elif g.sphere is not None:
                shapes.append(CollisionShape(link.name, "sphere", (float(g.sphere.radius),), T))
            elif g.cylinder is not None:
                size = (float(g.cylinder.radius), float(g.cylinder.length))
                shapes.append(CollisionShape(link.name, "cylinder", size, T))
            elif g.mesh is not None:
                scale = g.mesh.scale
                scale = (
                    (1.0, 1.0, 1.0) if scale is None else tuple(np.broadcast_to(scale, (3,)).astype(float))
                )
                mesh_path = Path(yourdfpy.filename_handler_magic(g.mesh.filename, dir=str(path.parent)))
                shapes.append(CollisionShape(link.name, "mesh", scale, T, mesh_path))
    return tuple(shapes)
