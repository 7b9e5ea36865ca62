"""Haptic encoders: shapes for both hands, the intra-finger mask, finger pooling, the graph bias."""

import pytest
import torch

from kinefuse.models import HAPTIC_ENCODERS, display_name, encoder_names, make_model
from kinefuse.models.haptic.joint16 import Joint16Encoder
from kinefuse.models.haptic.kinefuse import KineFuseEncoder

from .conftest import make_inputs

ENCODERS = encoder_names()

EXPECTED_TOKENS = {
    "vonly": lambda h: 0,
    "naive": lambda h: 1,
    "finger_mlp": lambda h: h.n_fingers,
    "joint16": lambda h: h.n_joints,
    "kinefuse": lambda h: h.n_fingers,
}


def test_registry_names():
    assert ENCODERS == ("vonly", "naive", "finger_mlp", "joint16", "kinefuse")
    assert set(HAPTIC_ENCODERS) == set(ENCODERS) - {"vonly"}
    assert [display_name(e) for e in ENCODERS] == ["V-only", "Naive", "FingerMLP", "16-token", "KineFuse"]


@pytest.mark.parametrize("which", ["hand", "tri_hand"])
@pytest.mark.parametrize("encoder", ENCODERS)
def test_output_shapes(encoder, which, request):
    spec = request.getfixturevalue(which)
    model = make_model(encoder, "smoke", spec).eval()
    A, B, h, T = make_inputs(model, batch=2)
    n_h = EXPECTED_TOKENS[encoder](spec)
    assert model.n_haptic_tokens == n_h and model.n_visual_tokens == 16
    z = model.tokens(A, B, h)
    assert z.shape == (2, 16 + n_h, 32)
    if encoder != "vonly":
        assert model.haptic_tokens(h).shape == (2, n_h, 32)
    out = model(A, B, h, T)
    assert out["dt"].shape == (2, 3) and out["dr6d"].shape == (2, 6) and out["T_new"].shape == (2, 4, 4)
    assert all(torch.isfinite(v).all() for v in (out["dt"], out["dr6d"], out["T_new"]))
    assert out["dt"].abs().max() <= 0.01  # |dt| <= n = 1 cm per axis


@pytest.mark.parametrize("encoder", ENCODERS)
def test_every_parameter_gets_a_gradient(encoder, hand):  # also what DistributedDataParallel needs
    model = make_model(encoder, "smoke", hand)
    A, B, h, T = make_inputs(model)
    out = model(A, B, h, T)
    (out["dt"].sum() * 100 + out["dr6d"].sum()).backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not missing


def _perturb_finger(h, spec, finger):
    h2 = h.clone()
    idx = [j for j in range(spec.n_joints) if spec.joint_finger[j] == finger]
    h2[:, idx] += torch.randn_like(h2[:, idx]) * 3.0
    return h2, idx


@pytest.mark.parametrize("which", ["hand", "tri_hand"])
@pytest.mark.parametrize("encoder", ["kinefuse", "joint16"])
def test_intra_finger_mask_blocks_cross_finger_attention(encoder, which, request):
    spec = request.getfixturevalue(which)
    enc = make_model(encoder, "smoke", spec).haptic.eval()
    assert isinstance(enc, KineFuseEncoder | Joint16Encoder)
    h = torch.randn(2, spec.n_joints, 4, 7)
    z = enc.intra_tokens(h)
    for finger in range(spec.n_fingers):
        h2, idx = _perturb_finger(h, spec, finger)
        z2 = enc.intra_tokens(h2)
        others = [j for j in range(spec.n_joints) if j not in idx]
        torch.testing.assert_close(z2[:, others], z[:, others], rtol=0, atol=1e-6)
        assert (z2[:, idx] - z[:, idx]).abs().max() > 1e-3
    # without the mask the same perturbation does leak: the test can fail
    full = enc.intra[0](enc.tokenizer(h))[0]
    full2 = enc.intra[0](enc.tokenizer(_perturb_finger(h, spec, 0)[0]))[0]
    assert (full2[:, -1] - full[:, -1]).abs().max() > 1e-4


@pytest.mark.parametrize("which", ["hand", "tri_hand"])
def test_pooled_finger_token_depends_only_on_its_finger(which, request):
    spec = request.getfixturevalue(which)
    enc = make_model("kinefuse", "smoke", spec).haptic.eval()
    h = torch.randn(2, spec.n_joints, 4, 7)
    f = enc.finger_tokens(h)
    assert f.shape == (2, spec.n_fingers, 32)
    for finger in range(spec.n_fingers):
        f2 = enc.finger_tokens(_perturb_finger(h, spec, finger)[0])
        changed = (f2 - f).abs().amax(dim=(0, 2)) > 1e-4
        assert changed.tolist() == [k == finger for k in range(spec.n_fingers)]
    # ...while the graph layers after pooling do mix fingers
    out, out2 = enc(h), enc(_perturb_finger(h, spec, 0)[0])
    assert ((out2 - out).abs().amax(dim=(0, 2)) > 1e-4).all()


def test_graph_bias_differs_between_pairs_and_gets_gradients(hand):
    enc = make_model("kinefuse", "smoke", hand).haptic
    bias = enc.graph_bias()
    F = hand.n_fingers
    assert bias.shape == (2, F, F)
    pf = torch.tensor(hand.pair_features)
    for i in range(F):
        for j in range(F):
            for k in range(F):
                for m in range(F):
                    if not torch.equal(pf[i, j], pf[k, m]):
                        assert (bias[:, i, j] - bias[:, k, m]).abs().max() > 1e-6
    h = torch.randn(2, hand.n_joints, 4, 7)
    enc(h).pow(2).sum().backward()
    for p in enc.graph_bias.mlp.parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0
    # the bias enters the logits: changing it changes the output
    with torch.no_grad():
        before = enc(h)
        enc.graph_bias.mlp[-1].bias.add_(torch.tensor([3.0, -3.0]))
        enc.graph_bias.mlp[-1].weight.mul_(5.0)
        assert (enc(h) - before).abs().max() > 1e-4
