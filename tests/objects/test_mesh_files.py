"""Mesh files as they come (objects/mesh_file.py): a textured scan (OBJ + MTL + PNG) loads, simulates and
renders with its texture; vertex-coloured PLY, a GLB scene of two parts and a multi-material OBJ load merged;
a mesh that cannot be used is refused in one line naming the file and the reason."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from kinefuse.cli.main import main
from kinefuse.errors import InputError
from kinefuse.models.render import HypothesisRenderer
from kinefuse.objects import TOOL_NAMES, Tool, get_tool, mjspec_meshes, resolve_tool
from kinefuse.objects.mesh_file import default_tool_name, read_mesh_file

SCAN = Path(__file__).parent / "fixtures" / "ycb_screwdriver" / "textured.obj"
# the quadrants of the test texture, as the image shows them: v up (OBJ), u to the right
TOP_LEFT, TOP_RIGHT, BOTTOM_LEFT, BOTTOM_RIGHT = (255, 0, 0), (255, 255, 0), (0, 0, 255), (0, 255, 255)
SIDE_VIEW = np.array(
    [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
)  # tool +z -> image right, +x -> down


def _load(path, **kwargs) -> Tool:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "not watertight": tested in test_from_mesh
        return Tool.from_mesh(path, **kwargs)


def _render(tool: Tool, size: int = 96, f: float = 200.0, z: float = 0.35):
    """RGB and depth of the tool seen from its -y side, +z to the right, centred."""
    c = (size - 1) / 2
    K = np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = SIDE_VIEW
    T[:3, 3] = [0.0, 0.0, z]
    r = HypothesisRenderer(tool, size)
    try:
        rgb, depth = r.render(K, T)
    finally:
        r.close()
    return rgb[0].astype(int), depth[0]


def _quadrant_image(px: int = 64) -> Image.Image:
    img = np.zeros((px, px, 3), np.uint8)
    h = px // 2
    img[:h, :h], img[:h, h:], img[h:, :h], img[h:, h:] = TOP_LEFT, TOP_RIGHT, BOTTOM_LEFT, BOTTOM_RIGHT
    return Image.fromarray(img)


def _textured_box(extents=(0.02, 0.02, 0.12)) -> trimesh.Trimesh:
    """A box whose UVs follow its position: u from x, v from z (so +z shows the image's top half)."""
    box = trimesh.creation.box(extents)
    v = box.vertices
    uv = np.stack(
        [(v[:, 0] - v[:, 0].min()) / np.ptp(v[:, 0]), (v[:, 2] - v[:, 2].min()) / np.ptp(v[:, 2])], 1
    )
    box.visual = trimesh.visual.TextureVisuals(uv=uv, image=_quadrant_image())
    return box


def _dominant(rgb: np.ndarray) -> str:
    """The colour name of a pixel by its channels: red, yellow, blue, cyan, green or other."""
    r, g, b = (int(c) > 60 for c in rgb[:3])
    return {
        (True, False, False): "red",
        (True, True, False): "yellow",
        (False, False, True): "blue",
        (False, True, True): "cyan",
        (False, True, False): "green",
    }.get((r, g, b), "other")


# ------------------------------------------------------------------ the scan fixture


def test_the_scan_fixture_loads_textured():
    loaded = read_mesh_file(SCAN)
    assert loaded.n_parts == 1 and len(loaded.textures) == 1
    tool = _load(SCAN)
    assert tool.name == "ycb_screwdriver"  # textured.obj is a scan's generic name: the folder names the tool
    (tex,) = tool.textures
    assert tex.image.shape == (256, 256, 3) and len(tex.face_index) == len(tool.mesh.faces) == 1199
    # the OBJ splits each vertex per face (3 texture coordinates per face): the geometry merges them back
    assert len(tex.vertex_index) == 3 * 1199 and len(tool.mesh.vertices) < 700
    # the object frame of docs/objects.md: bounding-box centre at the origin, long axis +z, metres
    np.testing.assert_allclose(tool.mesh.bounds.mean(axis=0), 0.0, atol=1e-12)
    assert tool.length == pytest.approx(0.216, abs=0.002) and tool.width == pytest.approx(0.034, abs=0.002)
    assert tool.tip_point[2] == pytest.approx(tool.length / 2)
    # the shaft is the tip end (less surface area in its last tenth than the handle's back)
    z = tool.mesh.vertices[:, 2]
    assert np.linalg.norm(tool.mesh.vertices[z > 0.09][:, :2], axis=1).max() < 0.005
    # face colours are the texture's: many colours, not a flat grey
    assert len(np.unique(tool.face_colors, axis=0)) > 100
    assert not np.allclose(tool.rgba[:3], 0.6)
    assert len(tool.convex_parts) == 8 and all(p.is_convex for p in tool.convex_parts)
    assert tool.to_dict()["textures"] == [tex.source]


def test_the_scan_fixture_renders_with_its_texture():
    tool = _load(SCAN)
    (mesh,) = [m for m in mjspec_meshes(tool) if not m.collision]
    assert mesh.image is not None and mesh.texcoords.shape == (len(mesh.vertices), 2)
    rgb, depth = _render(tool, size=128, f=200.0, z=0.4)
    on = depth > 0
    assert on.sum() > 300
    pixels = rgb[on]
    # the handle's blue and the shaft's grey both show (a flat colour would give one hue)
    blue = (pixels[:, 2] > pixels[:, 0] + 40) & (pixels[:, 2] > 80)
    grey = (np.ptp(pixels, axis=1) < 25) & (pixels.mean(axis=1) > 90)
    assert blue.mean() > 0.03 and grey.sum() > 5, (blue.mean(), grey.sum())
    assert len(np.unique(pixels // 16, axis=0)) > 20


def test_the_scan_fixture_simulates(tmp_path, capsys):
    out = tmp_path / "data"
    argv = ["generate", "--objects", str(SCAN), "--out", str(out), "--episodes", "1", "--frames", "3"]
    assert main([*argv, "--width", "96", "--height", "72"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["tools"]) == {"ycb_screwdriver"}
    assert manifest["tools"]["ycb_screwdriver"]["source"]["mesh"] == str(SCAN.resolve())
    import h5py

    with h5py.File(out / "train_00000.h5") as f:
        rgb, mask = f["rgb"][()], f["mask"][()].astype(bool)
    assert mask.any()
    tool_pixels = rgb[mask].astype(int)
    assert len(np.unique(tool_pixels // 16, axis=0)) > 5  # textured, not one flat colour


# ------------------------------------------------------------------ texture convention, formats, merging


def test_texture_coordinates_are_read_as_obj_and_gltf_mean_them(tmp_path):
    """v up from the image's bottom row, u to the right: the +z end shows the image's top half."""
    _textured_box().export(tmp_path / "box.obj")
    tool = _load(tmp_path / "box.obj", name="box", tip_point=[0, 0, 1])  # a box has no tip of its own
    assert len(tool.textures) == 1 and tool.length == pytest.approx(0.12)
    rgb, depth = _render(tool)
    c = 47  # image centre; a pixel 4 rows up is the tool's -x half, 4 down its +x half
    seen = {
        "tip, -x": _dominant(rgb[c - 3, c + 25]),
        "tip, +x": _dominant(rgb[c + 3, c + 25]),
        "back, -x": _dominant(rgb[c - 3, c - 25]),
        "back, +x": _dominant(rgb[c + 3, c - 25]),
    }
    assert depth[c, c + 25] > 0 and depth[c, c - 25] > 0
    assert seen == {"tip, -x": "red", "tip, +x": "yellow", "back, -x": "blue", "back, +x": "cyan"}, seen
    # the face colours sample the same texels
    z = tool.mesh.triangles_center[:, 2]
    assert {_dominant(c) for c in tool.face_colors[z > 0.04]} <= {"red", "yellow"}


def test_a_vertex_coloured_ply(tmp_path):
    mesh = trimesh.creation.capsule(height=0.1, radius=0.008, count=[16, 16]).subdivide_to_size(0.004)
    t = (mesh.vertices[:, 2] - mesh.vertices[:, 2].min()) / np.ptp(mesh.vertices[:, 2])
    colours = np.stack([255 * t, np.zeros_like(t), 255 * (1 - t), np.full_like(t, 255)], 1).astype(np.uint8)
    mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=colours)
    mesh.export(tmp_path / "gradient.ply")
    tool = _load(tmp_path / "gradient.ply", tip_point=[0, 0, 1])
    assert not tool.textures and len(np.unique(tool.face_colors, axis=0)) > 16
    # more colours than MuJoCo geoms should carry: baked into one texture of flat face colours
    (visual,) = [m for m in mjspec_meshes(tool) if not m.collision]
    assert visual.name.endswith("_visual_colours") and visual.image is not None
    rgb, depth = _render(tool)
    c = 47
    assert depth[c, c + 22] > 0 and depth[c, c - 22] > 0
    tip, back = rgb[c, c + 22], rgb[c, c - 22]
    assert tip[0] > tip[2] + 80 and back[2] > back[0] + 80, (tip, back)  # red at the +z end, blue at the back


def test_a_glb_scene_of_two_parts_is_merged(tmp_path):
    handle = _textured_box((0.02, 0.02, 0.06))
    shaft = trimesh.creation.cylinder(radius=0.003, height=0.08, sections=16)
    shaft.visual.face_colors = (20, 200, 20, 255)
    scene = trimesh.Scene()
    scene.add_geometry(
        handle, node_name="handle", transform=trimesh.transformations.translation_matrix([0, 0, -0.03])
    )
    scene.add_geometry(
        shaft, node_name="shaft", transform=trimesh.transformations.translation_matrix([0, 0, 0.04])
    )
    scene.export(tmp_path / "driver.glb")
    loaded = read_mesh_file(tmp_path / "driver.glb")
    assert loaded.n_parts == 2 and len(loaded.textures) == 1 and loaded.coloured.all()
    np.testing.assert_allclose(loaded.mesh.bounds[:, 2], [-0.06, 0.08], atol=1e-6)  # node transforms applied
    tool = _load(loaded, name="driver")
    assert tool.length == pytest.approx(0.14, abs=1e-6)
    (tex,) = tool.textures
    assert len(tex.face_index) == 12  # the box's faces; the shaft's are green
    shaft_faces = np.setdiff1d(np.arange(len(tool.mesh.faces)), tex.face_index)
    assert {_dominant(c) for c in tool.face_colors[shaft_faces]} == {"green"}
    names = [m.name for m in mjspec_meshes(tool) if not m.collision]
    assert names == ["driver_visual0", "driver_texture0"]
    rgb, depth = _render(tool)
    assert _dominant(rgb[47, 47 + 25]) == "green"  # the shaft at the tip end


def test_a_multi_material_obj_takes_its_material_colours(tmp_path):
    """Two materials with a colour and no texture (trimesh reads them as texture visuals without an image,
    which gave no face colours before)."""
    a = trimesh.creation.box([0.02, 0.02, 0.06])
    b = trimesh.creation.box([0.01, 0.01, 0.06])
    b.apply_translation([0, 0, 0.06])
    lines = ["mtllib two.mtl"] + [f"v {x} {y} {z}" for x, y, z in np.vstack([a.vertices, b.vertices])]
    lines += ["usemtl red"] + [f"f {i + 1} {j + 1} {k + 1}" for i, j, k in a.faces]
    lines += ["usemtl blue"] + [f"f {i + 9} {j + 9} {k + 9}" for i, j, k in b.faces]
    (tmp_path / "two.obj").write_text("\n".join(lines) + "\n")
    (tmp_path / "two.mtl").write_text("newmtl red\nKd 0.9 0.1 0.1\nnewmtl blue\nKd 0.1 0.1 0.9\n")
    tool = _load(tmp_path / "two.obj")
    assert tool.name == "two" and not tool.textures
    assert {_dominant(c) for c in tool.face_colors} == {"red", "blue"}
    assert len([m for m in mjspec_meshes(tool) if not m.collision]) == 2


def test_the_built_in_tools_take_no_new_path():
    for name in (*TOOL_NAMES, "variant:3"):
        tool = get_tool(name)
        assert tool.textures == () and "textures" not in tool.to_dict()
        visual = [m for m in mjspec_meshes(tool) if not m.collision]
        assert all(m.image is None for m in visual) and len(visual) == len(
            np.unique(tool.face_colors, axis=0)
        )


def test_default_tool_names(tmp_path):
    assert default_tool_name(tmp_path / "my_tool.stl") == "my_tool"
    assert default_tool_name(tmp_path / "030_fork" / "google_16k" / "textured.obj") == "030_fork"
    assert default_tool_name(tmp_path / "mug" / "meshes" / "model.obj") == "mug"


# ------------------------------------------------------------------ meshes that cannot be used


def _obj_with_material(tmp_path, mtl: str | None, texture: bytes | None = None) -> Path:
    _textured_box().export(tmp_path / "box.obj")
    obj = tmp_path / "box.obj"
    if mtl is not None:
        (tmp_path / "material.mtl").write_text(mtl)
    if texture is not None:
        (tmp_path / "material_0.png").write_bytes(texture)
    return obj


def test_a_missing_material_file(tmp_path):
    obj = _obj_with_material(tmp_path, None)
    (tmp_path / "material.mtl").unlink()
    with pytest.raises(
        InputError, match=r"box.obj'.*: the material file .*material.mtl' it names .* does not exist"
    ):
        Tool.from_mesh(obj)


def test_a_missing_or_broken_texture(tmp_path):
    obj = _obj_with_material(tmp_path, None)
    (tmp_path / "material_0.png").unlink()
    with pytest.raises(
        InputError, match=r"box.obj'.*: the texture .*material_0.png' named in material.mtl does"
    ):
        Tool.from_mesh(obj)
    _obj_with_material(tmp_path, None, texture=b"not a png at all")
    with pytest.raises(InputError, match=r"material_0.png' cannot be read as an image"):
        Tool.from_mesh(obj)


def test_a_gltf_with_its_image_beside_it(tmp_path):
    """A .gltf may name its image as a file beside it: read when there, refused in one line when missing."""
    _textured_box().export(tmp_path / "box.glb")
    scene = trimesh.load(tmp_path / "box.glb", force="scene")
    scene.export(tmp_path / "box.gltf")  # trimesh embeds the image: name it as a file instead
    doc = json.loads((tmp_path / "box.gltf").read_text())
    assert len(doc["images"]) == 1
    doc["images"] = [{"uri": "box_texture.png"}]
    (tmp_path / "box.gltf").write_text(json.dumps(doc))
    with pytest.raises(
        InputError, match=r"box.gltf'.*: the texture .*box_texture.png' named in box.gltf does not"
    ):
        Tool.from_mesh(tmp_path / "box.gltf")
    _quadrant_image().save(tmp_path / "box_texture.png")
    tool = _load(tmp_path / "box.gltf")
    assert len(tool.textures) == 1 and {_dominant(c) for c in tool.face_colors} <= {
        "red",
        "yellow",
        "blue",
        "cyan",
    }


def test_material_files_are_found_as_trimesh_finds_them(tmp_path):
    """Options before a texture's name, a path from another machine, several MTLs on one line: all found; a
    texture the mesh has no coordinates for is not used, with a warning."""
    obj = _obj_with_material(tmp_path, "newmtl material_0\nmap_Kd -s 1 1 1 C:\\scans\\material_0.png\n")
    assert len(_load(obj).textures) == 1
    (tmp_path / "other.mtl").write_text("newmtl unused\nKd 1 1 1\n")
    text = obj.read_text().replace("mtllib material.mtl", "mtllib material.mtl other.mtl")
    obj.write_text(text)
    assert len(_load(obj).textures) == 1
    obj.write_text("\n".join(line for line in text.splitlines() if not line.startswith("vt")) + "\n")
    with pytest.warns(UserWarning, match="material_0.png' its material names is not used"):
        assert _load_keeping_warnings(obj).textures == ()


def _load_keeping_warnings(path) -> Tool:
    return Tool.from_mesh(path)


def test_flat_and_degenerate_meshes(tmp_path):
    plane = trimesh.creation.box([0.02, 0.1, 1e-4])
    plane.vertices[:, 2] = 0.0  # a closed box squashed flat: a surface with no volume
    plane.export(tmp_path / "flat.stl")
    with pytest.raises(InputError, match=r"flat.stl'.*: is flat \(0 mm thick"):
        Tool.from_mesh(tmp_path / "flat.stl")
    line = "v 0 0 0\nv 0 0 0.05\nv 0 0 0.1\nv 0 0 0.15\nf 1 2 3\nf 2 3 4\nf 1 3 4\n"
    (tmp_path / "line.obj").write_text(line)
    with pytest.raises(InputError, match=r"line.obj'.*: every triangle is degenerate"):
        Tool.from_mesh(tmp_path / "line.obj")


def test_a_bad_texture_is_one_line_from_the_cli(tmp_path, capsys):
    obj = _obj_with_material(tmp_path, None)
    (tmp_path / "material_0.png").unlink()
    argv = [
        "generate",
        "--objects",
        str(obj),
        "--out",
        str(tmp_path / "d"),
        "--episodes",
        "1",
        "--frames",
        "2",
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert f"kinefuse generate: error: mesh path {str(obj)!r}: the texture" in err and "does not exist" in err
    assert not (tmp_path / "d").exists()


def test_resolve_tool_reads_a_mesh_file_once(tmp_path, monkeypatch):
    """The units check and the tool share one read of the file (a scan's texture is decoded once)."""
    import kinefuse.objects.mesh_file as mesh_file

    calls = []
    real = mesh_file.read_mesh_file
    monkeypatch.setattr(mesh_file, "read_mesh_file", lambda p: calls.append(p) or real(p))
    _textured_box().export(tmp_path / "once.obj")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        tool = resolve_tool(str(tmp_path / "once.obj"))
    assert tool.name == "once" and len(calls) == 1


def test_cli_warnings_are_one_line():
    """A scan that is not watertight warns; the command line prints it as one line, not Python's two."""
    from kinefuse.cli.main import _one_line_warnings

    with _one_line_warnings("generate"):
        text = warnings.formatwarning("mesh 'x.obj' is not watertight", UserWarning, "tool.py", 1)
    assert text == "kinefuse generate: warning: mesh 'x.obj' is not watertight\n"
