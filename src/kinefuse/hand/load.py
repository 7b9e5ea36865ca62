"""`load_hand`: a `HandSpec` from any URDF (parsed by yourdfpy) and its sensing layout.

Fingers come from the kinematic tree, not from names: with a sensing file, each declared tip link defines a
finger (the chain from the palm to it); without one, each leaf link below the palm does (leaves whose actuated
joints are a subset of another leaf's are the same finger). A finger's joints are the actuated revolute joints
on its chain, proximal to distal; fixed joints are skipped, mimic joints follow their source.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from pathlib import Path

import networkx as nx
import numpy as np
import yourdfpy

from kinefuse.errors import InputError
from kinefuse.hand.constants import KINEFUSE_HAND_URDF, SENSING_SUFFIX
from kinefuse.hand.features import PAIR_FEATURE_NAMES, finger_pair_features
from kinefuse.hand.kinematics import KinematicTree
from kinefuse.hand.mujoco_urdf import load_mesh
from kinefuse.hand.packages import resolve_mesh, search_path
from kinefuse.hand.sensing import FingerSensing, SensingLayout, load_sensing
from kinefuse.hand.spec import CollisionShape, FingerSpec, HandSpec

_SUPPORTED_JOINTS = ("revolute", "fixed")


def default_sensing_path(urdf: str | Path) -> Path:
    """The sensing file looked for next to a URDF: `<stem>.sensing.json`."""
    urdf = Path(urdf)
    return urdf.with_name(urdf.stem + SENSING_SUFFIX)


def load_hand(
    urdf: str | Path | None = None,
    sensing: str | Path | None = None,
    *,
    palm: str | None = None,
    package_path: str | Path | Sequence[str | Path] | None = None,
) -> HandSpec:
    """Build the HandSpec of a hand.

    Args:
        urdf: the URDF file; None for the KineFuse hand (`hand/assets/kinefuse_hand.urdf`).
        sensing: the sensing layout (schema in `kinefuse.hand.sensing`); None for `<urdf stem>.sensing.json`
            next to the URDF, or, when there is none, an inferred layout: one finger per leaf link, a contact
            sensor on every tip, no F/T.
        palm: the palm link (`--palm`), overriding the sensing file's `palm_link`; default the URDF root. Only
            the palm's subtree is the hand: links and joints above it (a mount, a wrist, an arm) are left out.
        package_path: folders searched for the packages of `package://` meshes before `ROS_PACKAGE_PATH`
            (`--package-path`; see `kinefuse.hand.packages`).

    Returns:
        The HandSpec.

    Raises:
        InputError: missing or malformed file, no revolute joints, unsupported joint types, a chain without a
            declared tip link, a sensing layout naming links or joints the URDF does not have, a mesh that
            cannot be found or read.
    """
    path = Path(KINEFUSE_HAND_URDF if urdf is None else urdf)
    model = _read_urdf(path)
    if sensing is None:
        candidate = default_sensing_path(path)
        layout = load_sensing(candidate) if candidate.is_file() else None
    else:
        layout = load_sensing(sensing)
    if palm is not None and (not isinstance(palm, str) or not palm):
        raise InputError(f"--palm: expected a link name, got {palm!r}")
    return _build(path, model, layout, palm, search_path(package_path))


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


def _build(
    path: Path, model: yourdfpy.URDF, layout: SensingLayout | None, palm_arg: str | None, search: tuple
) -> HandSpec:
    """Check the tree, find the fingers, and assemble the HandSpec.

    In stages: the link tree (`_link_tree`), its revolute joints (`_revolute_joints`), the palm and the hand
    below it (`_palm_link`, `_actuated_below_palm`), one FingerSpec per declared or inferred finger
    (`_finger_spec`, `_check_leaves`), then the per-joint arrays and pair features (`_hand_spec`).
    """
    robot = model.robot
    where_s = layout.path if layout is not None and layout.path is not None else "sensing layout"
    tree, root, joint_by_name = _link_tree(path, robot)
    revolute, actuated = _revolute_joints(path, robot, joint_by_name)
    palm = _palm_link(path, layout, palm_arg, where_s, tree, root)
    below_palm = nx.descendants(tree, palm) | {palm}
    if palm != root:  # the hand is the palm's subtree: a mount, a wrist or an arm above it is left out
        tree = nx.DiGraph(tree.subgraph(below_palm))
        actuated = _actuated_below_palm(path, palm, below_palm, actuated, revolute)
        root = palm
    actuated_names = {j.name for j in actuated}

    def chain_joints(tip: str) -> list[str]:
        nodes = nx.shortest_path(tree, palm, tip)
        return [tree.edges[u, v]["joint"] for u, v in zip(nodes[:-1], nodes[1:], strict=True)]

    link_order = [link.name for link in robot.links]
    leaves = [n for n in link_order if n in below_palm and tree.out_degree(n) == 0 and n != palm]
    if layout is None:
        layout = _infer_layout(leaves, chain_joints, actuated_names, [j.name for j in robot.joints])
        where_s = "inferred sensing layout"

    mesh_files = _resolve_meshes(path, model, below_palm, search)
    finger_specs: list[FingerSpec] = []
    owner: dict[str, str] = {}  # actuated joint -> the finger it is on
    for fs in layout.fingers:
        _check_tip_link(path, where_s, fs, tree, palm, below_palm)
        joints = tuple(j for j in chain_joints(fs.tip_link) if j in actuated_names)
        _check_finger_joints(path, where_s, fs, joints, palm, owner, joint_by_name)
        owner.update(dict.fromkeys(joints, fs.name))
        radius, centre = _tip_geometry(path, where_s, model, fs, tree, mesh_files)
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
    limits = [joint_by_name[j].limit for j in joint_names]
    lower = np.array([lim.lower for lim in limits], dtype=np.float64)
    upper = np.array([lim.upper for lim in limits], dtype=np.float64)
    return HandSpec(
        name=robot.name or path.stem,
        urdf_path=path,
        palm_link=palm,
        fingers=tuple(finger_specs),
        joint_names=joint_names,
        lower=lower,
        upper=upper,
        ft_mask=np.array([j in f.ft_joints for f in finger_specs for j in f.joints]),
        contact_mask=_contact_mask(finger_specs, q_col),
        pair_features=_pair_features(kin, finger_specs, q_col, lower, upper),
        pair_feature_names=PAIR_FEATURE_NAMES,
        kinematics=kin,
        collision_shapes=_collision_shapes(model, below_palm, mesh_files),
        sensing_path=layout.path,
        mesh_files=tuple(sorted(mesh_files.items())),
        package_path=tuple(str(p) for p in search),
        effort_limit=np.array([_limit_value(lim.effort) for lim in limits]),
        velocity_limit=np.array([_limit_value(lim.velocity) for lim in limits]),
    )


def _link_tree(path: Path, robot) -> tuple[nx.DiGraph, str, dict]:
    """The URDF's links as a tree (parent -> child edges carrying "joint"), its root link and the joints by
    name; the names must be unique, the joints revolute or fixed, and the links one tree with one root."""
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
    return tree, root, joint_by_name


def _revolute_joints(path: Path, robot, joint_by_name: dict) -> tuple[list, list]:
    """The revolute joints and, of them, the actuated ones (not mimics); each needs finite limits
    lower < upper and a non-zero axis, and a mimic joint must follow an actuated revolute joint."""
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
    return revolute, actuated


def _palm_link(
    path: Path,
    layout: SensingLayout | None,
    palm_arg: str | None,
    where_s: object,
    tree: nx.DiGraph,
    root: str,
) -> str:
    """The palm link: `--palm`, else the sensing layout's palm_link, else the URDF root."""
    palm = layout.palm_link if layout is not None and layout.palm_link is not None else root
    if palm_arg is not None:
        palm, where_palm = palm_arg, "--palm"
    else:
        where_palm = f"{where_s}: palm_link"
    if palm not in tree:
        raise InputError(f"{where_palm} {palm!r} is not a link of {path}")
    return palm


def _actuated_below_palm(path: Path, palm: str, below_palm: set, actuated: list, revolute: list) -> list:
    """The actuated joints of the hand below a palm that is not the URDF root; a mimic joint below the palm
    must follow one of them."""
    actuated = [j for j in actuated if j.child in below_palm]
    if not actuated:
        raise InputError(f"{path}: no revolute joint below the palm link {palm!r}")
    inside = {j.name for j in actuated}
    for j in revolute:
        if j.mimic is not None and j.child in below_palm and j.mimic.joint not in inside:
            raise InputError(f"{path}: joint {j.name!r} mimics {j.mimic.joint!r}, above the palm {palm!r}")
    return actuated


def _check_tip_link(
    path: Path, where_s: object, fs: FingerSensing, tree: nx.DiGraph, palm: str, below_palm: set
) -> None:
    """A finger's tip link is a link of the URDF below the palm."""
    if fs.tip_link not in tree:
        raise InputError(f"{where_s}: finger {fs.name!r} tip_link {fs.tip_link!r} is not a link of {path}")
    if fs.tip_link not in below_palm or fs.tip_link == palm:
        raise InputError(f"{where_s}: finger {fs.name!r} tip_link {fs.tip_link!r} is not below palm {palm!r}")


def _check_finger_joints(
    path: Path,
    where_s: object,
    fs: FingerSensing,
    joints: tuple[str, ...],
    palm: str,
    owner: dict[str, str],
    joint_by_name: dict,
) -> None:
    """A finger's actuated joints: at least one, none on another finger (`owner`), and its F/T joints among
    them."""
    if not joints:
        raise InputError(f"{where_s}: finger {fs.name!r} has no revolute joint between {palm!r} and its tip")
    for j in joints:
        if j in owner:
            raise InputError(f"{where_s}: joint {j!r} is on both finger {owner[j]!r} and finger {fs.name!r}")
    for j in fs.ft_joints:
        if j not in joint_by_name:
            raise InputError(f"{where_s}: finger {fs.name!r} F/T joint {j!r} does not exist in {path}")
        if j not in joints:
            raise InputError(f"{where_s}: F/T joint {j!r} is not an actuated joint of finger {fs.name!r}")


def _contact_mask(finger_specs: list[FingerSpec], q_col: dict[str, int]) -> np.ndarray:
    """Per joint, whether it is the last joint of a finger with a contact sensor."""
    contact_mask = np.zeros(len(q_col), dtype=bool)
    for f in finger_specs:
        if f.contact:
            contact_mask[q_col[f.joints[-1]]] = True
    return contact_mask


def _pair_features(
    kin: KinematicTree,
    finger_specs: list[FingerSpec],
    q_col: dict[str, int],
    lower: np.ndarray,
    upper: np.ndarray,
):
    """`finger_pair_features` of the fingers, in the kinematic tree's link and joint indices."""
    links = list(kin.links)
    return finger_pair_features(
        kin,
        finger_joints=[[q_col[j] for j in f.joints] for f in finger_specs],
        base_links=[links.index(f.base_link) for f in finger_specs],
        tip_links=[links.index(f.tip_link) for f in finger_specs],
        tip_centres_m=np.array([f.tip_centre_m for f in finger_specs]),
        lower=lower,
        upper=upper,
        finger_names=[f.name for f in finger_specs],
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
    path: Path,
    where_s: object,
    model: yourdfpy.URDF,
    fs: FingerSensing,
    tree: nx.DiGraph,
    mesh_files: dict[str, Path],
) -> tuple[float, tuple]:
    """Fingertip radius (m) and centre in the tip link frame.

    From the tip link's largest sphere collision when it has one; else inferred from the tip's geometry (see
    `_tip_from_points`); `tip_radius_m` of the sensing file overrides the radius.
    """
    spheres = [
        (c.geometry.sphere.radius, c.origin)
        for c in model.link_map[fs.tip_link].collisions
        if c.geometry is not None and c.geometry.sphere is not None
    ]
    if spheres:
        radius, origin = max(spheres, key=lambda s: s[0])
        centre = tuple(float(x) for x in (np.eye(4) if origin is None else origin)[:3, 3])
        if fs.tip_radius_m is not None:
            radius = float(fs.tip_radius_m)
        return float(radius), centre
    points, joint_origin = _tip_points(path, model, fs.tip_link, tree, mesh_files)
    if points is None:
        if fs.tip_radius_m is not None:
            return float(fs.tip_radius_m), (0.0, 0.0, 0.0)
        raise InputError(
            f"{where_s}: tip link {fs.tip_link!r} of {path} has no sphere collision and no geometry to infer "
            "a fingertip from; give tip_radius_m for it"
        )
    radius, centre = _tip_from_points(points, joint_origin, fs.tip_radius_m)
    if not TIP_RADIUS_RANGE_M[0] <= radius <= TIP_RADIUS_RANGE_M[1]:
        raise InputError(
            f"{where_s}: tip link {fs.tip_link!r} of {path}: the fingertip radius inferred from its "
            f"geometry, {radius * 1000:.1f} mm, is outside {TIP_RADIUS_RANGE_M[0] * 1000:.0f}-"
            f"{TIP_RADIUS_RANGE_M[1] * 1000:.0f} mm (mesh units not metres?); give tip_radius_m for it"
        )
    return radius, centre


TIP_RADIUS_RANGE_M = (0.002, 0.05)  # plausible fingertip radii; an inferred one outside is an error
_TIP_SLAB = 0.35  # share of the tip geometry's length (along the finger) whose cross-section gives the radius


def _tip_points(
    path: Path, model: yourdfpy.URDF, tip: str, tree: nx.DiGraph, mesh_files: dict[str, Path]
) -> tuple[np.ndarray | None, np.ndarray]:
    """Surface points (N, 3) of the rigid fingertip in the tip link frame, and the last joint's origin there.

    The rigid fingertip is the tip link and the links above it up to the child of the finger's last revolute
    joint (fixed joints only); their collision geometry, else their visual geometry. Points: None when none.
    """
    import trimesh

    group = [(tip, np.eye(4))]  # (link, T_tip_link)
    link = tip
    while True:
        parents = list(tree.predecessors(link))
        if not parents:
            break
        j = model.joint_map[tree.edges[parents[0], link]["joint"]]
        if j.type != "fixed":
            break
        T_parent_link = np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=np.float64)
        T_tip_link = group[-1][1] @ np.linalg.inv(T_parent_link)  # T_tip_parent
        link = parents[0]
        group.append((link, T_tip_link))
    joint_origin = group[-1][1][:3, 3].copy()  # the top link's origin is the last revolute joint's
    for kind in ("collisions", "visuals"):
        pts = []
        for name, T_tip_link in group:
            for el in getattr(model.link_map[name], kind):
                g = el.geometry
                if g is None:
                    continue
                T = T_tip_link @ (np.eye(4) if el.origin is None else np.asarray(el.origin, dtype=np.float64))
                if g.mesh is not None:
                    scale = np.broadcast_to(1.0 if g.mesh.scale is None else g.mesh.scale, (3,))
                    v = np.asarray(load_mesh(mesh_files[g.mesh.filename], f"mesh of link {name!r}").vertices)
                    v = v * scale
                elif g.box is not None:
                    v = trimesh.creation.box(extents=g.box.size).vertices
                elif g.cylinder is not None:
                    v = trimesh.creation.cylinder(radius=g.cylinder.radius, height=g.cylinder.length).vertices
                elif g.sphere is not None:
                    v = trimesh.creation.icosphere(subdivisions=2, radius=g.sphere.radius).vertices
                else:
                    continue
                pts.append(np.asarray(v, dtype=np.float64) @ T[:3, :3].T + T[:3, 3])
        if pts:
            return np.concatenate(pts), joint_origin
    return None, joint_origin


def _tip_from_points(
    points: np.ndarray, joint_origin: np.ndarray, radius: float | None
) -> tuple[float, tuple[float, float, float]]:
    """Radius and centre of the sphere that fits the distal end of a fingertip's geometry.

    The finger's distal direction d runs from the last joint's origin to the geometry's centre (its principal
    axis when they coincide); the radius is half the mean width of the cross-section over the distal
    `_TIP_SLAB` of the length along d, and the centre lies on the middle of that cross-section, one radius
    in from the farthest point along d: the sphere touches the pad and the end of the tip, not the joint.
    """
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    d = centre - joint_origin
    if np.linalg.norm(d) < 1e-3:
        _, _, vt = np.linalg.svd(points - points.mean(axis=0), full_matrices=False)
        d = (
            vt[0]
            if np.max((points - joint_origin) @ vt[0]) >= -np.min((points - joint_origin) @ vt[0])
            else -vt[0]
        )
    d = d / np.linalg.norm(d)
    s = (points - joint_origin) @ d
    lo, hi = float(s.min()), float(s.max())
    slab = points[s >= hi - _TIP_SLAB * (hi - lo)]
    perp = slab - np.outer((slab - joint_origin) @ d, d)
    _, _, vt = np.linalg.svd(perp - perp.mean(axis=0), full_matrices=False)
    e1 = vt[0] - (vt[0] @ d) * d
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    a, b = perp @ e1, perp @ e2
    width = 0.5 * ((a.max() - a.min()) + (b.max() - b.min()))
    r = float(radius) if radius is not None else 0.5 * float(width)
    mid = joint_origin + 0.5 * (a.max() + a.min()) * e1 + 0.5 * (b.max() + b.min()) * e2
    mid = mid - ((mid - joint_origin) @ d) * d  # on the axis through the cross-section's middle
    c = mid + (hi - r) * d
    return r, (float(c[0]), float(c[1]), float(c[2]))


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


def _resolve_meshes(path: Path, model: yourdfpy.URDF, links: set, search: tuple) -> dict[str, Path]:
    """{`<mesh filename>` as written: the resolved file} for the collision and visual meshes of `links`."""
    out: dict[str, Path] = {}
    for link in model.robot.links:
        if link.name not in links:
            continue
        for el in (*link.collisions, *link.visuals):
            g = el.geometry
            if g is not None and g.mesh is not None and g.mesh.filename not in out:
                out[g.mesh.filename] = resolve_mesh(g.mesh.filename, path, link.name, search)
    return out


def _collision_shapes(
    model: yourdfpy.URDF, links: set, mesh_files: dict[str, Path]
) -> tuple[CollisionShape, ...]:
    """The collision primitives of `links` (the hand); mesh files are resolved but read only on use."""
    shapes = []
    for link in model.robot.links:
        if link.name not in links:
            continue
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
                shapes.append(CollisionShape(link.name, "mesh", scale, T, mesh_files[g.mesh.filename]))
    return tuple(shapes)
