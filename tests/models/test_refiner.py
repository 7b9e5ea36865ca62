"""Fusion heads: haptic influence, the zero update, attention shares, config round trip, checkpoints."""

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from kinefuse.errors import InputError
from kinefuse.geometry import matrix_to_rot6d, rot6d_to_matrix
from kinefuse.models import RefinerConfig, encoder_names, make_model, model_from_config

from .conftest import make_inputs

ENCODERS = encoder_names()


@pytest.mark.parametrize("encoder", ENCODERS)
def test_zeroing_haptics_changes_fused_models_only(encoder, hand):
    model = make_model(encoder, "smoke", hand).eval()
    A, B, h, T = make_inputs(model)
    with torch.no_grad():
        full = model(A, B, h, T)
        zeroed = model(A, B, h, T, zero_modalities="all")
        zeros = model(A, B, torch.zeros_like(h), T)
    for key in ("dt", "dr6d"):
        diff = (full[key] - zeroed[key]).abs().max()
        if encoder == "vonly":
            assert diff == 0 and (full[key] - zeros[key]).abs().max() == 0
        else:
            assert diff > 1e-7 and (full[key] - zeros[key]).abs().max() > 1e-7


@pytest.mark.parametrize("modality", ["proprio", "ft", "contact"])
def test_each_modality_mask_matters(modality, hand):
    model = make_model("kinefuse", "smoke", hand).eval()
    A, B, h, T = make_inputs(model)
    h[..., 2] = (h[..., 2] > 0).float()
    with torch.no_grad():
        assert (
            model(A, B, h, T)["dr6d"] - model(A, B, h, T, zero_modalities=modality)["dr6d"]
        ).abs().max() > 0


def test_untrained_model_outputs_near_identity_and_zero_delta_keeps_pose(hand):
    model = make_model("kinefuse", "smoke", hand).eval()
    A, B, h, T = make_inputs(model)
    T[:, :3, :3] = rot6d_to_matrix(torch.tensor([[0.6, 0.8, 0.0, -0.8, 0.6, 0.0]]))
    with torch.no_grad():
        out = model(A, B, h, T)
        assert out["dt"].abs().max() < 1e-3
        assert (out["dr6d"] - torch.tensor([1.0, 0, 0, 0, 1, 0])).abs().max() < 0.1
        for lin in (model.trans_out, model.rot_out):
            lin.weight.zero_()
            lin.bias.zero_()
        out = model(A, B, h, T)
    assert torch.equal(out["dt"], torch.zeros(3, 3))
    torch.testing.assert_close(out["dr6d"], matrix_to_rot6d(torch.eye(3)).expand(3, 6))
    torch.testing.assert_close(out["T_new"], T, rtol=0, atol=1e-7)


def test_translation_update_is_bounded_by_one_cm(hand):
    model = make_model("naive", "smoke", hand).eval()
    A, B, h, T = make_inputs(model)
    with torch.no_grad():
        model.trans_out.weight.mul_(1e6)
        out = model(A, B, h, T)
    assert out["dt"].abs().max() <= 0.01 + 1e-9 and out["dt"].abs().max() > 0.009
    torch.testing.assert_close(out["T_new"][:, :3, 3], T[:, :3, 3] + out["dt"])


@pytest.mark.parametrize("encoder", ENCODERS)
def test_attention_shares_sum_to_one_per_head(encoder, hand):
    model = make_model(encoder, "smoke", hand).eval()
    A, B, h, T = make_inputs(model, batch=2)
    with torch.no_grad():
        plain = model(A, B, h, T)
        out = model(A, B, h, T, return_attention=True)
    assert "attn" not in plain
    for head in ("trans", "rot"):
        s = out["attn"][head]
        assert s.shape == (2, 2, 2)
        torch.testing.assert_close(s.sum(-1), torch.ones(2, 2))
        assert (s >= 0).all()
        keys = out["attn"][f"{head}_keys"]
        assert keys.shape == (2, 2, 16 + model.n_haptic_tokens)
        torch.testing.assert_close(keys[..., :16].sum(-1), s[..., 0])
        if encoder == "vonly":
            assert (s[..., 1] == 0).all()
        else:
            assert (s[..., 1] > 0).all()
    # the explicit attention path gives the same result as the fused kernel
    torch.testing.assert_close(out["dr6d"], plain["dr6d"], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out["dt"], plain["dt"], rtol=1e-5, atol=1e-8)


def test_config_json_round_trip_and_rebuild(hand, tmp_path):
    cfg = RefinerConfig.from_preset("kinefuse", "smoke", hand, masked_modalities=("ft",))
    text = cfg.to_json()
    json.loads(text)
    back = RefinerConfig.from_json(text)
    assert back == cfg and back.to_dict() == cfg.to_dict()
    model = model_from_config(cfg, seed=1)
    model.normalizer.fit(torch.randn(50, hand.n_joints, 4, 7) * 3 + 1)
    path = tmp_path / "model.safetensors"
    save_file(model.state_dict(), str(path))
    (tmp_path / "config.json").write_text(text)
    rebuilt = model_from_config(RefinerConfig.from_json((tmp_path / "config.json").read_text()), seed=2)
    rebuilt.load_state_dict(load_file(str(path)))
    torch.testing.assert_close(rebuilt.normalizer.std, model.normalizer.std)
    A, B, h, T = make_inputs(model)
    model.eval(), rebuilt.eval()
    with torch.no_grad():
        torch.testing.assert_close(rebuilt(A, B, h, T)["dr6d"], model(A, B, h, T)["dr6d"])


def test_same_seed_same_weights(hand):
    a, b = make_model("joint16", "smoke", hand, seed=3), make_model("joint16", "smoke", hand, seed=3)
    c = make_model("joint16", "smoke", hand, seed=4)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)


def test_bad_inputs_raise(hand):
    with pytest.raises(InputError, match="encoder"):
        make_model("transformer", "smoke", hand)
    with pytest.raises(InputError, match="preset"):
        make_model("kinefuse", "huge", hand)
    with pytest.raises(InputError, match="masked_modalities"):
        make_model("kinefuse", "smoke", hand, masked_modalities=("sight",))
    model = make_model("kinefuse", "smoke", hand)
    A, B, h, T = make_inputs(model)
    with pytest.raises(ValueError, match="haptics"):
        model(A, B, h[:, :-1], T)
    with pytest.raises(ValueError, match="haptics"):
        model(A, B, None, T)
    bad = h.clone()
    bad[0, 0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        model(A, B, bad, T)
    with pytest.raises(ValueError, match="A"):
        model(A[:, :3], B, h, T)
    with pytest.raises(ValueError, match="T_hyp"):
        model(A, B, h, T[:, :3])


def test_bf16_autocast_forward_is_finite_and_close(hand):
    model = make_model("kinefuse", "smoke", hand).eval()
    A, B, h, T = make_inputs(model)
    with torch.no_grad():
        ref = model(A, B, h, T)
        with torch.autocast("cpu", torch.bfloat16):
            out = model(A, B, h, T, return_attention=True)
    assert out["dt"].dtype == torch.float32 and out["T_new"].dtype == torch.float32
    assert torch.isfinite(out["T_new"]).all()
    assert (out["dr6d"] - ref["dr6d"]).abs().max() < 0.05
    torch.testing.assert_close(out["attn"]["rot"].sum(-1), torch.ones(3, 2), atol=1e-3, rtol=0)


def test_numpy_free_forward_keeps_pose_dtype(hand):
    model = make_model("vonly", "smoke", hand).eval()
    A, B, h, T = make_inputs(model)
    with torch.no_grad():
        out = model(A, B, None, T.double())
    assert out["T_new"].dtype == torch.float64
    assert np.allclose(out["T_new"][:, 3].numpy(), [0, 0, 0, 1])


def test_gated_dual_head_is_off_by_default_and_blends_when_on(hand):
    plain = make_model("kinefuse", "smoke", hand)
    assert not any(n.startswith(("gate", "haptic_head", "haptic_out")) for n, _ in plain.named_parameters())
    model = make_model("kinefuse", "smoke", hand, gated=True)
    A, B, h, T = make_inputs(model)
    out = model(A, B, h, T, return_attention=True)
    g = out["gate"]
    assert g.shape == (3,) and ((g > 0) & (g < 1)).all() and "attn" in out
    g1 = g[:, None]
    torch.testing.assert_close(out["dt"], g1 * out["dt_fused"] + (1 - g1) * out["dt_haptic"])
    torch.testing.assert_close(out["dr6d"], g1 * out["dr6d_fused"] + (1 - g1) * out["dr6d_haptic"])
    (out["dt"].sum() * 100 + out["dr6d"].sum()).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in model.parameters())
    with pytest.raises(InputError, match="gated"):
        make_model("vonly", "smoke", hand, gated=True)


def test_inference_copy_folds_batchnorm_and_gives_the_same_updates():
    torch.manual_seed(0)
    model = make_model("kinefuse", "smoke", seed=0)
    model.train()
    A, B = torch.rand(3, 6, 32, 32), torch.rand(3, 6, 32, 32)
    h = torch.rand(3, model.cfg.n_joints, model.cfg.tau, model.cfg.n_channels)
    T = torch.eye(4).expand(3, 4, 4).clone()
    T[:, 2, 3] = 0.3
    model(A, B, h, T)  # one training-mode pass so the BatchNorm statistics are not the identity
    model.eval()
    fused = model.inference_copy()
    assert model.training is False and fused is not model
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fused.visual.modules())
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.visual.modules())  # the original untouched
    convs = [m.weight for m in fused.visual.modules() if isinstance(m, torch.nn.Conv2d)]
    assert convs and all(w.is_contiguous(memory_format=torch.channels_last) for w in convs)
    assert all(
        m.weight.is_contiguous() for m in model.visual.modules() if isinstance(m, torch.nn.Conv2d)
    )  # the original's stay as saved
    with torch.no_grad():
        a, b = model(A, B, h, T), fused(A, B, h, T)
    for k in ("dt", "dr6d", "mask_logits"):
        assert torch.allclose(a[k], b[k], atol=1e-5), k
