"""ONNX Runtime for the tracker's network (kinefuse.models.runtime)."""

import copy

import numpy as np
import pytest
import torch

from kinefuse.models import encoder_names, make_model
from kinefuse.models import runtime as rt
from kinefuse.models.runtime import OnnxModule, onnx_copy

from .conftest import make_inputs

pytestmark = pytest.mark.skipif(not rt.onnx_available(), reason="onnx / onnxruntime not installed")


@pytest.mark.slow
@pytest.mark.parametrize("encoder", encoder_names())
def test_onnx_copy_gives_the_same_updates_at_any_batch(hand, encoder):
    model = make_model(encoder, "smoke", hand, seed=1, gated=encoder == "joint16").inference_copy()
    fast = onnx_copy(model.inference_copy())
    assert isinstance(fast.visual, OnnxModule) and isinstance(fast.trans_head, OnnxModule)
    assert isinstance(fast.haptic, OnnxModule) == (encoder != "vonly")
    assert fast.visual.n_tokens == model.visual.n_tokens  # the original's attributes
    for batch in (1, 5):  # exported at batch 1
        A, B, h, T = make_inputs(model, batch=batch, seed=batch)
        h = h if model.uses_haptics else None
        with torch.inference_mode():
            a, b = model(A, B, h, T), fast(A, B, h, T)
        for k in ("dt", "dr6d", "mask_logits", "T_new"):
            assert b[k].shape == a[k].shape
            assert torch.allclose(a[k].float(), b[k].float(), atol=1e-4), k


@pytest.mark.slow
def test_weights_and_none_outputs_come_back(hand):
    model = make_model("kinefuse", "smoke", hand, seed=2, focus="none").inference_copy()
    A, B, h, T = make_inputs(model, batch=2)
    fast = onnx_copy(model.inference_copy())
    with torch.inference_mode():
        tokens, mask = fast.visual(A, B)  # no object focus: the encoder returns (tokens, None)
        assert mask is None and tokens.shape == model.visual(A, B)[0].shape
        z = model.tokens(A, B, h)
        y, w = fast.trans_head(z, need_weights=True)  # weights asked: the PyTorch module answers
        y0, w0 = model.trans_head(z, need_weights=True)
    assert w is not None and torch.equal(w, w0) and torch.equal(y, y0)


@pytest.mark.slow
def test_a_disagreeing_export_stays_in_pytorch(hand, monkeypatch):
    model = make_model("kinefuse", "smoke", hand, seed=3).inference_copy()
    monkeypatch.setattr(rt, "MAX_EXPORT_DIFF", -1.0)  # no export can pass
    with pytest.warns(RuntimeWarning, match="visual stays in PyTorch"):
        fast = onnx_copy(model)
    assert not any(isinstance(m, OnnxModule) for m in fast.modules())


@pytest.mark.slow
def test_copies_are_pytorch_and_exports_are_cached(hand):
    model = make_model("kinefuse", "smoke", hand, seed=4).inference_copy()
    fast = onnx_copy(copy.deepcopy(model))
    n = len(rt._GRAPHS)
    again = onnx_copy(copy.deepcopy(fast))  # a copy is PyTorch again, wrapped anew from the cached graphs
    assert len(rt._GRAPHS) == n and isinstance(again.visual, OnnxModule)
    A, B, h, T = make_inputs(model, batch=1)
    with torch.inference_mode():
        np.testing.assert_allclose(fast(A, B, h, T)["dt"], again(A, B, h, T)["dt"], atol=1e-6)
