"""The touch channels (`kinefuse.data.touch`): each fingertip against the tool's surface at a hypothesis, and
a refiner that reads them end to end (training, per-frame evaluation, the Tracker, the ablation)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kinefuse.data.dataset import FrameDataset
from kinefuse.data.touch import SD_SCALE_M, Touch, site_joints, touch_reader
from kinefuse.errors import InputError
from kinefuse.geometry.se3 import perturb_pose
from kinefuse.hand import load_hand
from kinefuse.haptic_layout import N_CHANNELS, N_TOUCH
from kinefuse.objects import resolve_tool
from kinefuse.objects.surface import ToolSurface
from kinefuse.track.config import TrackerConfig


@pytest.fixture(scope="module")
def pencil():
    tool = resolve_tool("pencil")
    return tool, ToolSurface(tool)


def test_surface_query_signs_and_normals(pencil):
    tool, surface = pencil
    # points pushed out of and into the surface along its normals: signed distance +-d, and the normal of
    # the same face or a neighbour (the pencil is a hexagonal prism: 60 deg between faces)
    p, n = surface.points[::97], surface.normals[::97]
    for d in (0.002, -0.001):
        sd, normal = surface.query(p + d * n)
        assert np.allclose(sd, d, atol=5e-4)
        assert np.mean(np.sum(normal * n, axis=1)) > 0.8


def test_touch_channels_are_the_fingertips_in_the_hypothesis_frame(tiny_data, pencil):
    tool, surface = pencil
    hand = load_hand()
    fr = FrameDataset(tiny_data, split="train")[3]
    window, T_cam_palm = fr["haptics"].numpy(), fr["T_cam_palm"].numpy().astype(np.float64)
    touch = Touch(hand, window, T_cam_palm, surface, tool.radius)
    T = fr["T_cam_obj"].numpy().astype(np.float64)
    g = touch.channels(T)
    sites = site_joints(hand)
    assert g.shape == (hand.n_joints, window.shape[1], N_TOUCH) and len(sites) == hand.n_fingers
    others = np.setdiff1d(np.arange(hand.n_joints), sites)
    assert np.all(g[others] == 0) and np.all(g[sites, :, 0] == 1)
    # the newest step's fingertips, from the hand's kinematics, about the hypothesis' centre in camera axes
    # (radius units); the signed distance and normal of the surface at the hypothesis (normal in camera axes)
    tips = hand.tip_positions(window[:, -1, 0].astype(np.float64)) @ T_cam_palm[:3, :3].T + T_cam_palm[:3, 3]
    assert np.allclose(g[sites, -1, 1:4], (tips - T[:3, 3]) / tool.radius, atol=1e-5)
    sd, normal = surface.query((tips - T[:3, 3]) @ T[:3, :3])
    assert np.allclose(g[sites, -1, 4], sd / SD_SCALE_M, atol=1e-4)
    assert np.allclose(g[sites, -1, 5:8], normal @ T[:3, :3].T, atol=1e-5)
    # a hypothesis 1 cm off along the camera's x moves every site by -1 cm along x
    T2 = T.copy()
    T2[:3, 3] += [0.01, 0.0, 0.0]
    moved = (touch.channels(T2)[sites, -1, 1:4] - g[sites, -1, 1:4]) * tool.radius
    assert np.allclose(moved, [-0.01, 0.0, 0.0], atol=1e-6)
    batch = touch.channels(np.stack([T, T2]))
    assert batch.shape == (2, *g.shape) and np.allclose(batch[0], g)


def test_touch_needs_the_hand_and_refuses_vonly(pencil):
    tool, _ = pencil
    with pytest.raises(InputError, match="hand"):
        touch_reader(True, tool, None)
    from kinefuse.models import make_model

    with pytest.raises(InputError, match="V-only"):
        make_model("vonly", "smoke", touch=True)
    m = make_model("kinefuse", "smoke", touch=True)
    assert m.cfg.n_channels == N_CHANNELS + N_TOUCH and m.cfg.haptic_features == 4 * 15


@pytest.fixture(scope="module")
def touch_run(tiny_data, tiny_trainer, tmp_path_factory):
    out = tmp_path_factory.mktemp("touch_run") / "kinefuse"
    return out, tiny_trainer(tiny_data, out, val_every=2, val_frames=2, touch=True)


@pytest.mark.slow
def test_a_touch_model_trains_evaluates_and_tracks(touch_run, tiny_data):
    from kinefuse.eval.evaluate import perframe
    from kinefuse.models.checkpoint import load_run
    from kinefuse.track import Tracker
    from kinefuse.track.step import haptic_record

    out, summary = touch_run
    model, config = load_run(out)
    assert model.cfg.touch and config["train"]["touch"] is True
    hand, tool = load_hand(), resolve_tool("pencil")
    frames = FrameDataset(tiny_data, split="val")
    res = perframe(model, frames, tool, (0.0,), n_frames=2, hand=hand)
    assert np.isfinite(res["0.0"]["pos_cm"])
    with pytest.raises(InputError, match="hand"):
        perframe(model, frames, tool, (0.0,), n_frames=2)
    # the ablation that zeroes every haptic input zeroes the touch channels too: the output changes
    fr = frames[2]
    T0 = perturb_pose(fr["T_cam_obj"].double(), (5.0, 5.0), (0.005, 0.005), torch.Generator().manual_seed(1))
    touch = touch_reader(True, tool, hand)(fr)
    args = (fr["rgb"].numpy(), fr["depth"].numpy(), fr["K"].numpy().astype(np.float64), T0.numpy())
    kw = dict(iterations=1, touch=touch)
    full = model.refine(*args, fr["haptics"].numpy(), tool, **kw)[0]
    no_touch = model.refine(*args, fr["haptics"].numpy(), tool, zero_modalities=("touch",), **kw)[0]
    assert not np.allclose(full, no_touch)
    # the Tracker reads touch through the hand-eye transform, and refuses to track without it (its channels
    # would be zeros: a refiner trained with touch is lost without it)
    for T_cam_palm in (fr["T_cam_palm"].numpy().astype(np.float64), None):
        trk = Tracker(
            model,
            tool,
            hand,
            fr["K"].numpy().astype(np.float64),
            T_cam_palm=T_cam_palm,
            config=TrackerConfig(runtime="torch"),
        )
        trk.reset(fr["T_cam_obj"].numpy().astype(np.float64))
        args = (fr["rgb"].numpy(), fr["depth"].numpy(), haptic_record(fr["haptics"].numpy()), 0.0)
        if T_cam_palm is None:
            with pytest.raises(InputError, match="T_cam_palm"):
                trk.update(*args)
            continue
        assert np.all(np.isfinite(trk.update(*args).T_cam_obj))


@pytest.mark.slow
def test_gated_touch_run_and_vonly_refusals(tiny_data, tiny_trainer, tmp_path):
    from kinefuse.models.checkpoint import load_run
    from kinefuse.train.trainer import TrainConfig

    out = tmp_path / "gated"
    tiny_trainer(tiny_data, out, touch=True, gated=True)
    model, config = load_run(out)
    assert model.cfg.gated and model.cfg.touch and config["train"]["gated"] is True
    for flag, message in (("touch", "haptic-features"), ("gated", "--gated")):
        with pytest.raises(InputError, match=message):
            TrainConfig(
                encoder="vonly",
                preset="smoke",
                data=str(tiny_data),
                out=str(tmp_path / "v"),
                steps=1,
                **{flag: True},
            )
