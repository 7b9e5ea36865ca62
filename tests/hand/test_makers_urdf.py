"""A maker's URDF as published (issue 15): package:// meshes through ROS_PACKAGE_PATH / --package-path,
Collada meshes, mesh fingertips, --palm, the grasp check in `generate`, and the hand signature the Tracker
checks."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh

from kinefuse.cli.main import main
from kinefuse.errors import InputError
from kinefuse.hand import hand_signature, load_hand, signature_difference
from kinefuse.hand.load import _tip_from_points
from kinefuse.hand.mujoco_urdf import mujoco_urdf_text

from .conftest import ALLEGRO_PKG, write_allegro_package

K = np.array([[60.0, 0, 32], [0, 60.0, 24], [0, 0, 1]])


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.slow
def test_allegro_package_loads_with_no_edits(allegro, tmp_path, capsys):
    before = _files(allegro.parents[1])
    assert main(["hand", "--urdf", str(allegro)]) == 0
    out = capsys.readouterr().out
    assert "hand allegro_hand_right: 4 fingers, 16 joints, palm link 'palm_link'" in out
    # the fingertips are Collada meshes in millimetres: radius and centre inferred from them (12 mm sphere at
    # the tip link origin), not demanded from a sensing file
    assert out.count("r = 12.0 mm at (0.0, 0.0, 0.0) mm") == 4
    hand = load_hand(allegro)
    assert hand.n_joints == 16 and hand.sensing_path is None and not hand.ft_mask.any()
    assert all(p.is_file() and ALLEGRO_PKG in str(p) for _, p in hand.mesh_files)
    # MuJoCo compiles it; the Collada meshes were converted into the cache, the package is left as it was
    model = mujoco.MjSpec.from_string(mujoco_urdf_text(hand)).compile()
    assert model.nmesh == len(hand.mesh_files)
    assert sorted(p.suffix for p in (tmp_path / "mesh-cache").iterdir()) == [".stl"] * 4
    assert _files(allegro.parents[1]) == before
    ours = load_hand()
    np.testing.assert_allclose(hand.pair_features, ours.pair_features, atol=1e-6)


def test_package_path_flag_and_missing_package(allegro, monkeypatch, capsys):
    monkeypatch.delenv("ROS_PACKAGE_PATH")
    moved = allegro.parents[2] / "elsewhere" / "hand.urdf"  # outside its package: no folder above names it
    moved.parent.mkdir()
    moved.write_text(allegro.read_text())
    assert main(["hand", "--urdf", str(moved)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "hand.urdf" in err and "'palm_link'" in err and f"package {ALLEGRO_PKG!r} not found" in err
    assert "--package-path" in err
    assert main(["hand", "--urdf", str(moved), "--package-path", str(allegro.parents[1]), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n_joints"] == 16


def test_missing_and_unreadable_meshes(allegro, capsys):
    mesh = allegro.parents[1] / "meshes" / "link_1.0_0.STL"
    mesh.unlink()
    assert main(["hand", "--urdf", str(allegro)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'link_1.0'" in err and "link_1.0_0.STL" in err
    trimesh.creation.box(extents=[0.0196, 0.0196, 0.054]).export(mesh)
    (allegro.parents[1] / "meshes" / "link_3.0_tip_0.dae").write_text("<COLLADA>not really</COLLADA>")
    with pytest.raises(InputError, match=r"link_3.0_tip_0.dae: cannot read the mesh of link 'link_3.0_tip'"):
        load_hand(allegro)


@pytest.mark.slow
def test_palm_below_a_wrist(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "ros"))
    monkeypatch.setenv("KINEFUSE_MESH_CACHE", str(tmp_path / "cache"))
    urdf = write_allegro_package(
        tmp_path / "ros", wrist=True
    )  # forearm -> wrist_joint (revolute) -> palm_link
    assert main(["hand", "--urdf", str(urdf)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "wrist_joint" in err
    assert main(["hand", "--urdf", str(urdf), "--palm", "palm_link"]) == 0
    assert "16 joints, palm link 'palm_link'" in capsys.readouterr().out
    hand = load_hand(urdf, palm="palm_link")
    assert "forearm" not in hand.link_names and "wrist_joint" not in hand.joint_names
    ours = load_hand()
    q = ours.sample_q(3, seed=1)
    np.testing.assert_allclose(hand.tip_positions(q), ours.tip_positions(q), atol=1e-9)
    model = mujoco.MjSpec.from_string(mujoco_urdf_text(hand)).compile()
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "forearm") == -1
    assert main(["hand", "--urdf", str(urdf), "--palm", "nope"]) == 2
    assert "--palm 'nope' is not a link" in capsys.readouterr().err


def test_tip_from_a_capsule_mesh():
    # a capsule fingertip of radius 9 mm whose link starts at the joint: the sphere sits one radius in from
    # the far end, on the axis, and not at the joint origin
    r, length = 0.009, 0.03
    capsule = trimesh.creation.capsule(height=length, radius=r, count=[16, 16])
    capsule.apply_translation([0.0, 0.0, length / 2 + r])  # from z = 0 (the joint) to z = length + 2 r
    radius, centre = _tip_from_points(np.asarray(capsule.vertices), np.zeros(3), None)
    assert radius == pytest.approx(r, rel=0.05)
    np.testing.assert_allclose(centre, [0.0, 0.0, length + 2 * r - radius], atol=5e-4)


@pytest.mark.slow
def test_generate_with_the_allegro_package(allegro, tmp_path, capsys):
    out = tmp_path / "data"
    argv = [
        "generate",
        "--out",
        str(out),
        "--episodes",
        "1",
        "--frames",
        "8",
        "--width",
        "64",
        "--height",
        "48",
    ]
    assert main([*argv, "--hand-urdf", str(allegro), "--json"]) == 0
    captured = capsys.readouterr()
    assert "grasp: 0 of 1 episodes dropped the tool" in captured.err
    manifest = json.loads((out / "manifest.json").read_text())
    sig = manifest["hand"]["signature"]
    assert sig["name"] == "allegro_hand_right" and sig["ft_joints"] == [] and len(sig["joint_names"]) == 16
    assert manifest["hand"]["source"]["urdf"] == str(allegro.resolve())
    (ep,) = manifest["episodes"]
    assert ep["dropped"] == 0 and ep["frames"] == 8 and ep["attempts"] == 1
    assert ep["contact_share"] > 0.5 and ep["tip_contact_share"] > 0.5
    summary = json.loads(captured.out)
    assert summary["grasp"]["dropped_episodes"] == 0

    from kinefuse.data.io import dataset_hand

    assert signature_difference(sig, hand_signature(dataset_hand(out))) is None


@pytest.mark.slow
def test_tracker_refuses_another_hand(allegro):
    from kinefuse.track import Tracker
    from kinefuse.track.inputs import TrackerInputError

    other = load_hand(allegro)
    with pytest.raises(TrackerInputError) as err:
        Tracker.from_run("kinefuse-cpu", K, hand=other)
    msg = str(err.value)
    assert "\n" not in msg and "allegro_hand_right" in msg and "kinefuse_hand" in msg and "F/T" in msg
    assert Tracker.from_run("kinefuse-cpu", K, hand=load_hand()).hand.n_joints == 16  # no signature: ours
    assert Tracker.from_run("vonly-cpu", K, hand=other).hand is other  # a vision-only model reads no haptics


def test_signature_names_the_difference(tmp_path):
    ours = load_hand()
    assert signature_difference(hand_signature(ours), hand_signature(load_hand())) is None
    from kinefuse.hand import TRI_HAND_URDF

    msg = signature_difference(hand_signature(ours), hand_signature(load_hand(TRI_HAND_URDF)))
    assert "9 joints, trained on 16" in msg
    copy = tmp_path / "kinefuse_hand.urdf"
    copy.write_text(ours.urdf_path.read_text().replace("<robot", "<!-- edited -->\n<robot", 1))
    sensing = ours.sensing_path.read_text()
    (tmp_path / "kinefuse_hand.sensing.json").write_text(sensing)
    assert "another URDF" in signature_difference(hand_signature(ours), hand_signature(load_hand(copy)))
