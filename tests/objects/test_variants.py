"""The procedural tool family `variant:N`: deterministic from N, different across N, physically plausible,
usable wherever a tool is named; the three built-in tools unchanged bit for bit."""

import numpy as np
import pytest

from kinefuse.errors import InputError
from kinefuse.objects import (
    check_tool_spec,
    get_tool,
    make_variant,
    resolve_tool,
    spec_record,
    tool_from_record,
)
from kinefuse.objects.record import mesh_digest
from kinefuse.objects.variants import STICK_DIAMETER, is_variant_name

# mesh_digest of the built-ins as of the commit before the variants (vertices and faces, object frame)
BUILTIN_DIGESTS = {
    "pencil": "f4d9ae1e5c8695df068d06618e7411e31e17e521c10cdb2b069b9cd5da249ba0",
    "screwdriver": "55cf582937d4adb53d2790f9dd452e7736d911a589554edc34af75d94d9f6c30",
    "marker": "3a770fd84296f294e3f9d8972435e3e841a5a8005dc77ad9f3fbe3eed737ab1a",
}
SEEDS = range(16)


def test_builtin_tools_are_unchanged():
    for name, digest in BUILTIN_DIGESTS.items():
        assert mesh_digest(get_tool(name)) == digest, name


@pytest.mark.slow
def test_a_variant_is_deterministic_and_differs_across_seeds():
    a, b = make_variant(7), make_variant(7)
    assert a.name == "variant:7"
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
    np.testing.assert_array_equal(a.mesh.visual.face_colors, b.mesh.visual.face_colors)
    np.testing.assert_array_equal(a.model_points, b.model_points)
    digests = {mesh_digest(make_variant(s)) for s in SEEDS}
    assert len(digests) == len(SEEDS)  # every seed its own tool
    lengths = [make_variant(s).length for s in SEEDS]
    assert np.ptp(lengths) > 0.03  # and they vary in size, not only in detail


@pytest.mark.parametrize("seed", SEEDS)
def test_variants_are_closed_hand_held_tools(seed):
    t = make_variant(seed)
    m = t.mesh
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    ext = m.extents
    assert 0.09 - 1e-9 <= ext[2] <= 0.21 + 1e-9  # length
    assert STICK_DIAMETER[0] * 0.8 <= max(ext[:2]) <= 0.031  # what the hand's grasp closes on
    np.testing.assert_allclose(m.bounds.mean(0), 0.0, atol=1e-12)  # the object frame
    assert t.tip_point[2] == pytest.approx(m.bounds[1, 2]) and t.symmetry in ("none", "axis")
    lo = np.min([p.bounds[0] for p in t.convex_parts], axis=0)
    hi = np.max([p.bounds[1] for p in t.convex_parts], axis=0)
    np.testing.assert_allclose(lo, m.bounds[0], atol=1e-12)
    np.testing.assert_allclose(hi, m.bounds[1], atol=1e-12)
    assert sum(p.volume for p in t.convex_parts) < 1.1 * m.volume


def test_variant_names_everywhere_a_tool_is_named():
    assert check_tool_spec("variant:3") == "variant:3"
    assert resolve_tool("variant:3") is get_tool("variant:3")
    rec = spec_record("variant:3")
    assert rec["source"] == {"builtin": "variant:3"} and rec["signature"]["builtin"]
    assert rec["signature"]["mesh_sha256"] == mesh_digest(make_variant(3))
    assert tool_from_record(rec) is get_tool("variant:3")
    rec["signature"]["mesh_sha256"] = "0" * 64  # recorded by another version of the generator
    with pytest.raises(InputError, match="variant generator changed"):
        tool_from_record(rec, "manifest.json")
    for bad in ("variant:-1", "variant:07", "variant:", "variant:x", f"variant:{2**31}"):
        assert not is_variant_name(bad) or bad.endswith(str(2**31))
        with pytest.raises(InputError, match="--objects .*variant:N"):
            check_tool_spec(bad)
