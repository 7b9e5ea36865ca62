"""The hand URDFs compile in MuJoCo and its forward kinematics agrees with HandSpec.fk."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from kinefuse.hand import KINEFUSE_HAND_URDF, TRI_HAND_URDF, load_hand


@pytest.mark.parametrize("urdf", [KINEFUSE_HAND_URDF, TRI_HAND_URDF], ids=["kinefuse_hand", "tri_hand"])
def test_fk_agrees_with_mujoco(urdf):
    spec = load_hand(urdf)
    model = mujoco.MjSpec.from_file(str(urdf)).compile()
    data = mujoco.MjData(model)
    # every URDF link stays a body (fusestatic off); every actuated joint is a hinge with the same limits
    assert model.nbody == len(spec.link_names) + 1
    qadr = []
    for k, name in enumerate(spec.joint_names):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert jid >= 0 and model.jnt_type[jid] == mujoco.mjtJoint.mjJNT_HINGE
        np.testing.assert_allclose(model.jnt_range[jid], [spec.lower[k], spec.upper[k]])
        qadr.append(model.jnt_qposadr[jid])
    assert model.nq == spec.n_joints
    palm = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, spec.palm_link)
    body = {link: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, link) for link in spec.link_names}
    assert min(body.values()) > 0
    qs = spec.sample_q(8, seed=11)
    T = spec.fk(qs)
    for b, q in enumerate(qs):
        data.qpos[qadr] = q
        mujoco.mj_kinematics(model, data)
        R_w_palm, t_w_palm = data.xmat[palm].reshape(3, 3), data.xpos[palm]
        for link, i in body.items():
            p_palm = R_w_palm.T @ (data.xpos[i] - t_w_palm)
            R_palm = R_w_palm.T @ data.xmat[i].reshape(3, 3)
            np.testing.assert_allclose(p_palm, T[link][b, :3, 3], atol=1e-6, err_msg=link)
            np.testing.assert_allclose(R_palm, T[link][b, :3, :3], atol=1e-6, err_msg=link)


def test_mujoco_collision_geoms_and_masses():
    spec = load_hand()
    model = mujoco.MjModel.from_xml_path(str(KINEFUSE_HAND_URDF))
    colliding = {
        model.geom_bodyid[g] for g in range(model.ngeom) if model.geom_contype[g] or model.geom_conaffinity[g]
    }
    names = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in colliding}
    assert names == set(spec.link_names)  # every link, palm included, has collision geometry
    for f in spec.fingers:
        tip = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f.tip_link)
        spheres = [g for g in range(model.ngeom) if model.geom_bodyid[g] == tip and model.geom_type[g] == 2]
        assert spheres and np.isclose(model.geom_size[spheres[0], 0], f.tip_radius)
    palm = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "palm")
    assert model.body_mass[palm] == pytest.approx(0.4)
    links = [b for b in range(1, model.nbody) if b != palm]
    assert all(0.005 < model.body_mass[b] < 0.1 for b in links)
    assert 0.8 < model.body_mass.sum() < 1.5  # kg, Allegro-class
