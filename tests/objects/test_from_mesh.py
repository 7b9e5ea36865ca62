"""Tool.from_mesh: a user's mesh file into the object frame, with checked input."""

import warnings

import numpy as np
import pytest
import trimesh

from kinefuse.errors import InputError
from kinefuse.objects import Tool, get_tool


def _export(mesh: trimesh.Trimesh, path) -> str:
    mesh.export(path)
    return str(path)


def test_stl_round_trip(tmp_path):
    pencil = get_tool("pencil")
    tool = Tool.from_mesh(_export(pencil.mesh, tmp_path / "pencil.stl"), n_points=300, seed=5)
    assert tool.name == "pencil"
    np.testing.assert_allclose(tool.mesh.bounds, pencil.mesh.bounds, atol=1e-7)  # STL stores float32
    assert tool.mesh.volume == pytest.approx(pencil.mesh.volume, rel=1e-5)
    assert tool.diameter == pytest.approx(pencil.diameter, abs=1e-7)
    np.testing.assert_allclose(tool.tip_point, pencil.tip_point, atol=1e-7)
    assert tool.model_points.shape == (300, 3) and tool.seed == 5
    _, dist, _ = tool.closest_surface_points(tool.model_points)
    assert dist.max() < 1e-6
    assert tool.sdf(np.zeros(3)) > 0


def test_obj_rotated_translated_is_brought_to_frame(tmp_path):
    screwdriver = get_tool("screwdriver")
    mesh = screwdriver.mesh.copy()
    R = trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0])  # +z -> +x
    mesh.apply_transform(R)
    mesh.apply_translation([0.3, -0.2, 0.5])
    tool = Tool.from_mesh(_export(mesh, tmp_path / "driver.obj"), name="driver", symmetry="none")
    assert tool.name == "driver"
    np.testing.assert_allclose(tool.mesh.bounds.mean(axis=0), 0.0, atol=1e-12)
    assert tool.length == pytest.approx(0.170, abs=1e-6)
    assert tool.width == pytest.approx(0.025, abs=1e-6)
    # the tip (the narrow blade end) is at +z, on the axis
    np.testing.assert_allclose(tool.tip_point, [0.0, 0.0, 0.085], atol=1e-6)
    assert tool.diameter == pytest.approx(screwdriver.diameter, abs=1e-6)
    for part in tool.convex_parts:
        assert part.is_convex
    lo = np.min([p.bounds[0] for p in tool.convex_parts], axis=0)
    hi = np.max([p.bounds[1] for p in tool.convex_parts], axis=0)
    np.testing.assert_allclose(np.r_[lo, hi], tool.mesh.bounds.ravel(), atol=1e-9)


def test_axis_and_tip_point_choose_the_orientation(tmp_path):
    marker = get_tool("marker")
    mesh = marker.mesh.copy()
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))  # tip: +z -> -y
    path = _export(mesh, tmp_path / "marker.ply")
    tool = Tool.from_mesh(path, symmetry="axis", axis=[0, 1, 0], tip_point=[0, -0.06, 0])
    np.testing.assert_allclose(tool.tip_point, [0, 0, 0.065], atol=1e-9)
    # pointing the tip the other way flips the tool
    flipped = Tool.from_mesh(path, axis=[0, 1, 0], tip_point=[0, 0.06, 0])
    assert flipped.tip_point[2] == pytest.approx(0.065)
    v = flipped.mesh.vertices
    near_top = v[v[:, 2] > v[:, 2].max() - 1e-3]
    assert np.linalg.norm(near_top[:, :2], axis=1).max() > 0.007  # the wide cap end is now the +z end


def test_convex_mesh_is_one_part(tmp_path):
    box = trimesh.creation.box([0.02, 0.03, 0.1])
    tool = Tool.from_mesh(_export(box, tmp_path / "box.stl"), rgba=[0.2, 0.4, 0.6, 1.0])
    assert len(tool.convex_parts) == 1
    np.testing.assert_allclose(tool.rgba, [0.2, 0.4, 0.6, 1.0])
    assert sorted(tool.mesh.extents) == pytest.approx([0.02, 0.03, 0.1])
    assert tool.length == pytest.approx(0.1)


def test_millimetre_mesh_is_refused_then_scaled(tmp_path):
    mesh = get_tool("pencil").mesh.copy()
    mesh.apply_scale(1000.0)
    path = _export(mesh, tmp_path / "pencil_mm.stl")
    with pytest.raises(InputError, match="millimetres"):
        Tool.from_mesh(path)
    tool = Tool.from_mesh(path, scale=0.001)
    assert tool.length == pytest.approx(0.150, abs=1e-6)


def test_bad_inputs(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        Tool.from_mesh(tmp_path / "missing.stl")
    garbage = tmp_path / "garbage.stl"
    garbage.write_bytes(b"\x00\x01 this is not a mesh" * 3)
    with pytest.raises(InputError, match="garbage.stl"):
        Tool.from_mesh(garbage)
    empty = tmp_path / "empty.obj"
    empty.write_text("# no geometry\n")
    with pytest.raises(InputError, match="empty.obj"):
        Tool.from_mesh(empty)
    box = _export(trimesh.creation.box([0.01, 0.01, 0.05]), tmp_path / "box.stl")
    with pytest.raises(InputError, match="symmetry"):
        Tool.from_mesh(box, symmetry="sixfold")
    with pytest.raises(InputError, match="scale"):
        Tool.from_mesh(box, scale=-1.0)
    with pytest.raises(InputError, match="axis"):
        Tool.from_mesh(box, axis=[0, 0])


def test_open_mesh_warns(tmp_path):
    mesh = get_tool("marker").mesh.copy()
    mesh.update_faces(np.arange(len(mesh.faces)) != 0)
    path = _export(mesh, tmp_path / "open.obj")
    with pytest.warns(UserWarning, match="not watertight"):
        tool = Tool.from_mesh(path)
    assert tool.length == pytest.approx(0.130, abs=1e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Tool.from_mesh(_export(get_tool("marker").mesh, tmp_path / "closed.obj"))
