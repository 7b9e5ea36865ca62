import numpy as np
import pytest
import torch
import trimesh

from kinefuse.geometry.rotations import matrix_to_rot6d
from kinefuse.geometry.se3 import egocentric_delta, perturb_pose
from kinefuse.train.losses import LossConfig, SurfaceSDF, total_loss

CFG = LossConfig()


@pytest.fixture(scope="module")
def box_geom():
    mesh = trimesh.creation.box(extents=(0.02, 0.02, 0.1))
    pts, faces = trimesh.sample.sample_surface_even(mesh, 4000, seed=0)
    return {
        "model_pts": torch.as_tensor(pts[:500], dtype=torch.float64),
        "sdf": SurfaceSDF(torch.as_tensor(pts), torch.as_tensor(mesh.face_normals[faces])),
        "tip_radius": torch.full((2,), 0.012, dtype=torch.float64),
        "hand_pt_radius": torch.full((3,), 0.005, dtype=torch.float64),
    }


def _batch(B=4, seed=0):
    T_gt = torch.eye(4, dtype=torch.float64).repeat(B, 1, 1)
    T_gt[:, 2, 3] = 0.3
    # fingertips touching the +x and -x faces (centre one radius away), hand points well outside
    tips_obj = torch.tensor([[0.01 + 0.012, 0.0, 0.0], [-0.01 - 0.012, 0.0, 0.02]], dtype=torch.float64)
    hand_obj = torch.tensor([[0.03, 0, 0], [-0.03, 0, 0], [0, 0.03, 0.01]], dtype=torch.float64)
    to_cam = lambda p: p + T_gt[:, None, :3, 3]  # noqa: E731  (identity rotation)
    batch = {
        "T_gt": T_gt,
        "T_hyp": perturb_pose(T_gt, (1.0, 10.0), (0.002, 0.01), torch.Generator().manual_seed(seed)),
        "tips_cam": to_cam(tips_obj.expand(B, -1, -1)),
        "tip_contact": torch.ones(B, 2, dtype=torch.float64),
        "hand_pts_cam": to_cam(hand_obj.expand(B, -1, -1)),
    }
    return batch


def _pred_for(T_hyp, T_target):
    dt, dR = egocentric_delta(T_hyp, T_target)
    return {"dt": dt, "dr6d": matrix_to_rot6d(dR), "T_new": T_target}


def test_signed_distance_sign_and_value(box_geom):
    p = torch.tensor([[[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.0, 0.06]]], dtype=torch.float64)
    sd = box_geom["sdf"](p)[0]
    assert sd[0] < 0 and sd[1] > 0 and sd[2] > 0
    assert abs(sd[0] + 0.01) < 1e-3 and abs(sd[1] - 0.01) < 1e-6 and abs(sd[2] - 0.01) < 1e-6


def test_every_term_zero_for_perfect_prediction(box_geom):
    b = _batch()
    out = total_loss(_pred_for(b["T_hyp"], b["T_gt"]), b, box_geom, CFG)
    for k in ("pose", "add", "attr", "pen", "loss"):
        assert out[k].item() == pytest.approx(0.0, abs=1e-12), k


def test_every_term_positive_for_wrong_prediction(box_geom):
    b = _batch()
    T_wrong = b["T_gt"].clone()
    T_wrong[:, 0, 3] += 0.02  # 2 cm along x: one fingertip sinks in, the other leaves the surface
    out = total_loss(_pred_for(b["T_hyp"], T_wrong), b, box_geom, CFG)
    for k in ("pose", "add", "attr", "pen", "loss"):
        assert out[k].item() > 0, k
    assert out["add"].item() == pytest.approx(2.0, rel=1e-6)  # 2 cm in units of n = 1 cm


def test_losses_give_gradients(box_geom):
    b = _batch()
    dt = torch.zeros(4, 3, dtype=torch.float64, requires_grad=True)
    pred = _pred_for(b["T_hyp"], b["T_gt"])
    T_new = pred["T_new"].clone()
    T_new[:, :3, 3] = T_new[:, :3, 3] + 0.02 + dt
    out = total_loss({"dt": dt, "dr6d": pred["dr6d"], "T_new": T_new}, b, box_geom, CFG)
    out["loss"].backward()
    assert torch.isfinite(dt.grad).all() and dt.grad.abs().sum() > 0


def test_loss_config_rejects_negative_weights():
    with pytest.raises(ValueError):
        LossConfig(lambda_add=-1.0)
    assert np.isclose(LossConfig().to_dict()["trans_norm_m"], 0.01)
