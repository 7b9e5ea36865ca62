"""The built-in tools: frame, size, model points, diameter, convex parts, colours, signed distance."""

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial.distance import pdist

from kinefuse.errors import InputError
from kinefuse.objects import TOOL_NAMES, Tool, get_tool
from kinefuse.objects.catalog import BLUE, BUILDERS

# (length, width across the long axis), m: the specification in docs/objects.md
SPEC = {"pencil": (0.150, 0.008), "screwdriver": (0.170, 0.025), "marker": (0.130, 0.018)}


@pytest.fixture(params=TOOL_NAMES)
def tool(request) -> Tool:
    return get_tool(request.param)


def test_registry():
    assert set(TOOL_NAMES) == set(SPEC)
    assert get_tool("pencil") is get_tool("pencil")
    with pytest.raises(InputError, match="pencil, screwdriver, marker"):
        get_tool("hammer")


def test_watertight_and_outward(tool):
    assert tool.mesh.is_watertight and tool.mesh.is_winding_consistent
    assert tool.mesh.volume > 0
    assert tool.mesh.area_faces.min() > 0


def test_size_matches_spec(tool):
    length, width = SPEC[tool.name]
    assert abs(tool.length - length) < 1e-3
    assert abs(tool.width - width) < 1e-3
    ext = tool.mesh.extents
    assert ext[2] > 3 * max(ext[0], ext[1])  # the long axis is z


def test_frame_origin_axis_tip(tool):
    np.testing.assert_allclose(tool.mesh.bounds.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_array_equal(tool.axis, [0.0, 0.0, 1.0])
    assert tool.tip_point[2] == pytest.approx(tool.mesh.bounds[1, 2], abs=1e-12)
    np.testing.assert_allclose(tool.tip_point[:2], 0.0, atol=1e-12)
    _, dist, _ = trimesh.proximity.closest_point(tool.mesh, tool.tip_point[None])
    assert dist[0] < 1e-9  # the tip is on the surface


@pytest.mark.slow
def test_model_points_on_surface_and_seeded(tool):
    assert tool.model_points.shape == (1000, 3) and tool.model_points.dtype == np.float64
    _, dist, _ = trimesh.proximity.closest_point(tool.mesh, tool.model_points)
    assert dist.max() < 1e-6
    again = BUILDERS[tool.name](seed=0)
    other = BUILDERS[tool.name](seed=1)
    np.testing.assert_array_equal(again.model_points, tool.model_points)
    assert np.abs(other.model_points - tool.model_points).max() > 1e-3
    with pytest.raises(ValueError):
        tool.model_points[0, 0] = 1.0  # read-only


def test_diameter_brute_force(tool):
    assert tool.diameter == pytest.approx(pdist(tool.mesh.vertices).max(), rel=1e-12)
    assert tool.radius == pytest.approx(tool.diameter / 2)


def test_convex_parts(tool):
    assert len(tool.convex_parts) == len(tool.part_names) >= 2
    for part in tool.convex_parts:
        assert part.is_convex and part.is_watertight and part.volume > 0
    lo = np.min([p.bounds[0] for p in tool.convex_parts], axis=0)
    hi = np.max([p.bounds[1] for p in tool.convex_parts], axis=0)
    np.testing.assert_allclose(lo, tool.mesh.bounds[0], atol=1e-12)
    np.testing.assert_allclose(hi, tool.mesh.bounds[1], atol=1e-12)
    # every surface point lies in (or on) some part: the union covers the solid
    pts = tool.model_points
    covered = np.zeros(len(pts), bool)
    for part in tool.convex_parts:
        plane_d = np.einsum("ij,ij->i", part.face_normals, part.triangles[:, 0])
        covered |= np.all(pts @ part.face_normals.T - plane_d <= 1e-9, axis=1)
    assert covered.all()
    # and it does not overshoot much: the parts' total volume is close to the solid's
    total = sum(p.volume for p in tool.convex_parts)
    assert tool.mesh.volume <= total * (1 + 1e-9) and total < 1.02 * tool.mesh.volume


def test_signed_distance_sign_and_magnitude(tool):
    far = np.array([[1.0, 1.0, 1.0]])
    assert tool.sdf(np.zeros(3)) > 0  # the centre is inside
    sd_far = tool.signed_distance(far)
    _, d_far, _ = trimesh.proximity.closest_point(tool.mesh, far)
    assert sd_far.shape == (1,) and sd_far[0] == pytest.approx(-d_far[0])
    pts, face = trimesh.sample.sample_surface(tool.mesh, 200, seed=np.random.default_rng(3))
    normals = tool.mesh.face_normals[face]
    step = 2e-4
    sd_in = tool.sdf(pts - step * normals)
    sd_out = tool.sdf(pts + step * normals)
    assert np.all(sd_in > 0) and np.all(sd_in <= step + 1e-12)
    assert np.all(sd_out < 0) and np.all(sd_out >= -step - 1e-12)
    assert tool.sdf(np.zeros((2, 5, 3))).shape == (2, 5)
    with pytest.raises(InputError, match="points"):
        tool.sdf(np.zeros((4, 2)))
    with pytest.raises(InputError, match="points"):
        tool.sdf([[np.nan, 0.0, 0.0]])


@pytest.mark.slow
def test_closest_surface_points(tool):
    q = np.random.default_rng(0).uniform(-0.1, 0.1, (4, 50, 3))
    closest, dist, face = tool.closest_surface_points(q)
    assert closest.shape == (4, 50, 3) and dist.shape == (4, 50) and face.shape == (4, 50)
    np.testing.assert_allclose(np.linalg.norm(q - closest, axis=-1), dist, atol=1e-12)
    np.testing.assert_allclose(np.abs(tool.sdf(q)), dist, atol=1e-12)
    _, on, _ = trimesh.proximity.closest_point(tool.mesh, closest.reshape(-1, 3))
    assert on.max() < 1e-9


def test_colours_and_summary(tool):
    colors = tool.face_colors
    assert colors.shape == (len(tool.mesh.faces), 4) and colors.dtype == np.uint8
    assert len(np.unique(colors, axis=0)) >= 2
    assert tool.rgba.shape == (4,) and np.all((0 <= tool.rgba) & (tool.rgba <= 1))
    summary = json.loads(json.dumps(tool.to_dict()))
    assert summary["name"] == tool.name and summary["symmetry"] == tool.symmetry
    assert summary["length_m"] == pytest.approx(SPEC[tool.name][0], abs=1e-3)


def test_symmetries():
    assert get_tool("pencil").symmetry == "none"
    assert get_tool("screwdriver").symmetry == "none"
    assert get_tool("marker").symmetry == "axis"


def test_pencil_painted_flat_breaks_symmetry():
    pencil = get_tool("pencil")
    blue = np.all(pencil.face_colors == BLUE, axis=1)
    assert blue.sum() > 0
    normals = pencil.mesh.face_normals[blue]
    np.testing.assert_allclose(normals, np.tile([0.0, 1.0, 0.0], (len(normals), 1)), atol=1e-9)
    # hexagon: 8 mm across corners along x, 6.93 mm across flats along y
    assert pencil.mesh.extents[0] == pytest.approx(0.008, abs=1e-12)
    assert pencil.mesh.extents[1] == pytest.approx(0.008 * np.cos(np.pi / 6), abs=1e-12)


def test_screwdriver_blade():
    sd = get_tool("screwdriver")
    tip_ring = sd.mesh.vertices[np.abs(sd.mesh.vertices[:, 2] - sd.tip_point[2]) < 1e-12]
    width = np.ptp(tip_ring, axis=0)
    assert width[0] == pytest.approx(0.006, abs=1e-6) and width[1] == pytest.approx(0.0008, abs=1e-6)


def test_tool_checks_its_fields():
    pencil = get_tool("pencil")
    kwargs = dict(
        name="x",
        mesh=pencil.mesh,
        convex_parts=pencil.convex_parts,
        model_points=pencil.model_points,
        diameter=pencil.diameter,
        radius=pencil.radius,
        tip_point=pencil.tip_point,
        axis=pencil.axis,
        symmetry="none",
        rgba=pencil.rgba,
        part_names=pencil.part_names,
    )
    Tool(**kwargs)
    for key, bad in [
        ("symmetry", "sixfold"),
        ("axis", [0.0, 0.0, 2.0]),
        ("radius", 1.0),
        ("model_points", np.zeros((5, 2))),
        ("rgba", [1.0, 0.0, 0.0]),
        ("name", ""),
        ("part_names", ("a",)),
    ]:
        with pytest.raises(InputError, match=key if key != "name" else "name"):
            Tool(**{**kwargs, key: bad})
