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
