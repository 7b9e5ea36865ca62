"""Each tool compiles into a MuJoCo model as a free body with its convex parts as mesh geoms."""

import mujoco
import numpy as np
import pytest

from kinefuse.errors import InputError
from kinefuse.objects import TOOL_NAMES, add_to_spec, get_tool, mjspec_meshes
from kinefuse.objects.mjspec import COLLISION_GROUP, VISUAL_GROUP


def _geom_world_vertices(model, data, g):
    mid = model.geom_dataid[g]
    start, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
    v = model.mesh_vert[start : start + n].astype(np.float64)
    return data.geom_xpos[g] + v @ data.geom_xmat[g].reshape(3, 3).T


def test_mjspec_meshes_names_and_split():
    tool = get_tool("pencil")
    meshes = mjspec_meshes(tool, prefix="obj_")
    names = [m.name for m in meshes]
    assert len(set(names)) == len(names) and all(n.startswith("obj_pencil_") for n in names)
    collision = [m for m in meshes if m.collision]
    visual = [m for m in meshes if not m.collision]
    assert len(collision) == len(tool.convex_parts)
    assert sum(len(m.faces) for m in visual) == len(tool.mesh.faces)
    assert len(visual) == len(np.unique(tool.face_colors, axis=0))


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_tool_compiles_as_free_body(name):
    tool = get_tool(name)
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
    body = spec.worldbody.add_body(name=name, pos=[0.0, 0.0, 0.2])
    body.add_freejoint()
    geoms = add_to_spec(spec, body, tool, density=700.0)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)

    n_parts = len(tool.convex_parts)
    assert len(geoms) == model.nmesh == model.ngeom - 1
    assert model.nq == 7 and model.nv == 6
    bid = model.body(name).id
    # mass from the collision parts only, about density * volume
    assert model.body_mass[bid] == pytest.approx(700.0 * tool.mesh.volume, rel=0.1)
    coll = [g for g in range(model.ngeom) if model.geom_group[g] == COLLISION_GROUP]
    vis = [g for g in range(model.ngeom) if model.geom_group[g] == VISUAL_GROUP]
    assert len(coll) == n_parts and len(vis) == model.ngeom - 1 - n_parts
    assert all(model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0 for g in vis)
    # the body frame is the object frame: compiled geoms put the vertices where the tool has them
    offset = np.array([0.0, 0.0, 0.2])
    world = np.vstack([_geom_world_vertices(model, data, g) for g in coll]) - offset
    np.testing.assert_allclose(world.min(axis=0), tool.mesh.bounds[0], atol=1e-6)
    np.testing.assert_allclose(world.max(axis=0), tool.mesh.bounds[1], atol=1e-6)
    vis_world = np.vstack([_geom_world_vertices(model, data, g) for g in vis]) - offset
    assert np.abs(vis_world.max(axis=0) - tool.mesh.bounds[1]).max() < 1e-6
    # it falls onto the floor and stays finite
    for _ in range(200):
        mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos)) and data.qpos[2] < 0.2


def test_add_to_spec_checks_density():
    spec = mujoco.MjSpec()
    with pytest.raises(InputError, match="density"):
        add_to_spec(spec, spec.worldbody.add_body(), get_tool("marker"), density=0.0)


def test_method_form_without_visual_geoms():
    tool = get_tool("marker")
    spec = mujoco.MjSpec()
    body = spec.worldbody.add_body(name="marker")
    body.add_freejoint()
    geoms = tool.add_to_spec(spec, body, prefix="t0_", visual=False)
    model = spec.compile()
    assert len(geoms) == model.ngeom == len(tool.convex_parts)
    assert model.geom(0).name.startswith("t0_marker_")
