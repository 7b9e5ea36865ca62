"""Tiny URDF and sensing-file writers for the hand tests."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from kinefuse.hand import load_hand


def finger_xml(name: str, y: float, joint_type: str = "revolute", tip: bool = True) -> str:
    """One finger on `palm`: joints `<name>_j0`, `<name>_j1` of type `joint_type`, links `<name>_l0`,
    `<name>_l1` and, with `tip`, a fixed tip link `<name>_tip` with a 1 cm sphere."""
    limit = '<limit lower="-1" upper="1" effort="1" velocity="1"/>' if joint_type != "fixed" else ""
    box = '<collision><origin xyz="0 0 0.02"/><geometry><box size="0.01 0.01 0.04"/></geometry></collision>'
    out = f"""
  <link name="{name}_l0">{box}</link>
  <joint name="{name}_j0" type="{joint_type}"><parent link="palm"/><child link="{name}_l0"/>
    <origin xyz="0 {y} 0.02"/><axis xyz="0 1 0"/>{limit}</joint>
  <link name="{name}_l1">{box}</link>
  <joint name="{name}_j1" type="{joint_type}"><parent link="{name}_l0"/><child link="{name}_l1"/>
    <origin xyz="0 0 0.04"/><axis xyz="0 1 0"/>{limit}</joint>"""
    if tip:
        out += f"""
  <link name="{name}_tip"><collision><geometry><sphere radius="0.01"/></geometry></collision></link>
  <joint name="{name}_tipj" type="fixed"><parent link="{name}_l1"/><child link="{name}_tip"/>
    <origin xyz="0 0 0.04"/></joint>"""
    return out


def urdf_xml(*fingers: str) -> str:
    """A robot with a box palm and the given finger XML snippets."""
    palm = '<link name="palm"><collision><geometry><box size="0.02 0.08 0.04"/></geometry></collision></link>'
    return f'<?xml version="1.0"?>\n<robot name="tiny">\n  {palm}{"".join(fingers)}\n</robot>\n'


@pytest.fixture
def write(tmp_path: Path):
    """write(name, text) -> path of a file in tmp_path."""

    def _write(name: str, text: str | dict) -> Path:
        path = tmp_path / name
        path.write_text(json.dumps(text) if isinstance(text, dict) else text)
        return path

    return _write


@pytest.fixture
def tiny():
    """The tiny-URDF builders: `tiny.finger(name, y, joint_type, tip)`, `tiny.robot(*fingers)`."""
    return SimpleNamespace(finger=finger_xml, robot=urdf_xml)


@pytest.fixture(scope="session")
def hand():
    """The KineFuse hand's HandSpec."""
    return load_hand()


# ---- an Allegro-like hand as its maker publishes it: a ROS package with package:// meshes ------------------
ALLEGRO_PKG = "allegro_hand_description"


def _allegro_names() -> dict[str, str]:
    """Our hand's link and joint names -> Allegro's (joint_0.0 ... joint_15.0, link_3.0_tip, palm_link)."""
    names = {"palm": "palm_link"}
    for f, finger in enumerate(("index", "middle", "ring", "thumb")):
        for k in range(4):
            names[f"{finger}_joint_{k}"] = f"joint_{4 * f + k}.0"
            names[f"{finger}_link_{k}"] = f"link_{4 * f + k}.0"
        names[f"{finger}_tip"] = f"link_{4 * f + 3}.0_tip"
        names[f"{finger}_tip_joint"] = f"joint_{4 * f + 3}.0_tip"
    return names


def _collada_mm(mesh, path: Path) -> None:
    """Write `mesh` (metres) as Collada in millimetres (`<unit meter="0.001">`), as CAD exports often are."""
    import trimesh

    mm = mesh.copy()
    mm.apply_scale(1000.0)
    text = trimesh.exchange.dae.export_collada(mm).decode()
    text = text.replace("<up_axis>", '<unit meter="0.001" name="millimeter"/><up_axis>', 1)
    path.write_text(text)


def write_allegro_package(root: Path, wrist: bool = False) -> Path:
    """`root/allegro_hand_description/` (package.xml, urdf/, meshes/) made from our hand's URDF:
    Allegro names, every box a `package://` STL mesh, every fingertip sphere a millimetre Collada mesh, no
    `<mujoco>` block and no sensing file. With `wrist`, a forearm link and a revolute wrist joint sit above
    the palm (Shadow style). Returns the URDF path."""
    import re
    import xml.etree.ElementTree as ET

    import trimesh

    from kinefuse.hand import KINEFUSE_HAND_URDF

    pkg = root / ALLEGRO_PKG
    (pkg / "urdf").mkdir(parents=True)
    (pkg / "meshes").mkdir()
    (pkg / "package.xml").write_text(
        f'<?xml version="1.0"?>\n<package format="2"><name>{ALLEGRO_PKG}</name><version>1.0.0</version>'
        "<description>Allegro-like test hand</description><maintainer email='a@b.c'>t</maintainer>"
        "<license>BSD</license></package>\n"
    )
    names = _allegro_names()
    robot = ET.parse(KINEFUSE_HAND_URDF).getroot()
    robot.set("name", "allegro_hand_right")
    for el in list(robot):
        if el.tag == "mujoco":
            robot.remove(el)
    for el in robot.iter():
        for attr in ("name", "link"):
            if el.tag in ("link", "joint", "parent", "child") and el.get(attr) in names:
                el.set(attr, names[el.get(attr)])
    for link in robot.iter("link"):
        for kind in ("visual", "collision"):
            for k, el in enumerate(link.findall(kind)):
                geom = el.find("geometry")
                box, sphere = geom.find("box"), geom.find("sphere")
                if box is not None:
                    size = [float(s) for s in box.get("size").split()]
                    file = f"{link.get('name')}_{k}.STL"
                    trimesh.creation.box(extents=size).export(pkg / "meshes" / file)
                    geom.remove(box)
                elif sphere is not None:
                    file = f"{link.get('name')}_{k}.dae"
                    r = float(sphere.get("radius"))
                    _collada_mm(trimesh.creation.icosphere(subdivisions=2, radius=r), pkg / "meshes" / file)
                    geom.remove(sphere)
                else:
                    continue
                ET.SubElement(geom, "mesh", filename=f"package://{ALLEGRO_PKG}/meshes/{file}")
    text = ET.tostring(robot, encoding="unicode")
    if wrist:
        forearm = (
            '<link name="forearm"><inertial><mass value="1.0"/><inertia ixx="1e-3" ixy="0" ixz="0" '
            'iyy="1e-3" iyz="0" izz="1e-3"/></inertial><collision><origin xyz="0 0 -0.15"/><geometry>'
            '<cylinder radius="0.03" length="0.2"/></geometry></collision></link>'
            '<joint name="wrist_joint" type="revolute"><parent link="forearm"/><child link="palm_link"/>'
            '<axis xyz="0 1 0"/><limit lower="-0.5" upper="0.5" effort="5" velocity="1"/></joint>'
        )
        text = re.sub(r"(<robot[^>]*>)", r"\1" + forearm, text, count=1)
    urdf = pkg / "urdf" / "allegro_hand_description_right.urdf"
    urdf.write_text('<?xml version="1.0"?>\n' + text + "\n")
    return urdf


@pytest.fixture
def allegro(tmp_path: Path, monkeypatch):
    """The Allegro-like package under tmp_path/ros (on ROS_PACKAGE_PATH); a fresh mesh cache. -> URDF path."""
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "ros"))
    monkeypatch.setenv("KINEFUSE_MESH_CACHE", str(tmp_path / "mesh-cache"))
    return write_allegro_package(tmp_path / "ros")
