"""Issue 36: the training step's faster paths compute what the plain ones do (the segmenter's channels-last
gradients bit for bit; attention under the CPU's bf16 autocast in float32)."""

import torch

from kinefuse.models import layers, visual


def _segmenter_grads(monkeypatch, plain: bool) -> list[torch.Tensor]:
    if plain:
        monkeypatch.setattr(visual, "_channels_last_grad", lambda x: x)
    torch.manual_seed(0)
    seg = visual.ToolSegmenter(width=8).train()
    g = torch.Generator().manual_seed(1)
    A, B = torch.rand(3, 6, 16, 16, generator=g), torch.rand(3, 6, 16, 16, generator=g).requires_grad_()
    (seg(A, B) * torch.rand(3, 1, 16, 16, generator=g)).sum().backward()
    return [p.grad for p in seg.parameters()] + [B.grad]


def test_segmenter_gradients_are_bit_identical_to_the_plain_upsampling(monkeypatch):
    fast = _segmenter_grads(monkeypatch, plain=False)
    plain = _segmenter_grads(monkeypatch, plain=True)
    assert all(torch.equal(a, b) for a, b in zip(fast, plain, strict=True))


def test_segmenter_inference_builds_no_extra_graph_node():
    seg = visual.ToolSegmenter(width=8).eval()
    with torch.no_grad():
        out = seg(torch.rand(1, 6, 16, 16), torch.rand(1, 6, 16, 16))
    assert out.grad_fn is None and out.shape == (1, 1, 16, 16)


def test_attention_under_cpu_bf16_autocast_runs_in_float32():
    torch.manual_seed(0)
    attn = layers.MultiHeadAttention(32, 4).train()
    x = torch.randn(2, 5, 32, requires_grad=True)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        y, _ = attn(x)
    y.float().sum().backward()
    assert y.dtype == torch.bfloat16 and torch.isfinite(x.grad).all()
    qkv = attn.qkv(x).detach().to(torch.bfloat16).float()  # the bf16 projections autocast hands on
    q, k, v = qkv.view(2, 5, 3, 4, 8).permute(2, 0, 3, 1, 4).unbind(0)
    ref = torch.nn.functional.scaled_dot_product_attention(q, k, v).to(torch.bfloat16)
    got = layers._sdpa(q.to(torch.bfloat16), k.to(torch.bfloat16), v.to(torch.bfloat16), None, 0.0)
    assert got.dtype == torch.bfloat16 and torch.equal(got, ref)
