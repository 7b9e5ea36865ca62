"""`kinefuse bench model`: refiner size and speed per encoder, crop rendering rate, per-frame latency.

Figures (flat keys "<encoder>/<figure>"): parameters, token counts, forward (eval, no grad) and
forward+backward (train mode, AdamW step) pairs/s at batch 32 in float32 and bfloat16 autocast; crops/s of
`make_crops` (render + warp + XYZ) at batch 32; the latency of two refinement iterations with rendering for
one frame (ms); peak resident memory of the process (MB, ru_maxrss: the process-wide peak so far).
"""

from __future__ import annotations

import platform
import resource
import time
from functools import partial

import numpy as np
import torch

BATCH = 32
TOOL = "pencil"
IMAGE_PX = 480  # side of the synthetic observed frame used for crops and latency (quick: half)


def _median_rate(fn, n_items: int, reps: int, warmup: int) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return n_items / float(np.median(times))


def _frame(tool, size_px: int = IMAGE_PX, seed: int = 0):
    """A synthetic observation of the tool (rendered alone, full frame) and its pose: rgb, depth, K, T."""
    from kinefuse.geometry import random_rotation
    from kinefuse.models.render import HypothesisRenderer

    T = np.eye(4)
    T[:3, :3] = np.asarray(random_rotation(generator=seed, dtype=torch.float64))
    T[:3, 3] = (0.01, -0.01, 0.35)
    f = 1.2 * size_px
    K = np.array([[f, 0.0, (size_px - 1) / 2], [0.0, f, (size_px - 1) / 2], [0.0, 0.0, 1.0]])
    r = HypothesisRenderer(tool, size_px)
    rgb, depth = r.render(K, T)
    r.close()
    return rgb[0], depth[0], K, T


def _forward(model, A, B_obs, h, T, bf16: bool) -> None:
    with torch.no_grad(), torch.autocast("cpu", torch.bfloat16, enabled=bf16):
        model(A, B_obs, h, T)


def _train_step(model, opt, A, B_obs, h, T, bf16: bool) -> None:
    with torch.autocast("cpu", torch.bfloat16, enabled=bf16):
        o = model(A, B_obs, h, T)
    loss = o["dt"].pow(2).sum() + (o["dr6d"] - model.rot6d_offset).pow(2).sum()
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()


def _cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def bench_model(preset: str, args) -> dict:
    """Benchmark every encoder of the refiner at `preset`.

    `args.quick`: fewer repetitions and a smaller frame; optional `args.encoders` (names) and `args.batch`
    (default 32) narrow it down, for tests.
    """
    from kinefuse.config import get_preset
    from kinefuse.geometry import perturb_pose
    from kinefuse.hand import load_hand
    from kinefuse.models.crops import make_crops
    from kinefuse.models.factory import make_model
    from kinefuse.models.registry import encoder_names
    from kinefuse.models.render import get_renderer
    from kinefuse.objects import get_tool

    p = get_preset(preset)
    quick = bool(getattr(args, "quick", False))
    reps, warmup = (1, 1) if quick else (10, 3)
    encoders = getattr(args, "encoders", None) or encoder_names()
    batch = int(getattr(args, "batch", None) or BATCH)
    hand = load_hand()
    tool = get_tool(TOOL)
    torch.manual_seed(0)
    out: dict = {
        "preset": p.name,
        "batch": batch,
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "cpu": _cpu_name(),
    }
    rgb, depth, K, T = _frame(tool, IMAGE_PX // 2 if quick else IMAGE_PX)
    S = p.crop_px
    T_hyp = perturb_pose(np.broadcast_to(T, (batch, 4, 4)).copy(), generator=1)
    renderer = get_renderer(tool, S)
    out["crops_per_s"] = round(
        _median_rate(
            lambda: make_crops(rgb, depth, K, T_hyp, tool, S, renderer=renderer), batch, reps, warmup
        ),
        1,
    )
    A, B_obs, _ = make_crops(rgb, depth, K, T_hyp, tool, S, renderer=renderer)
    T_t = torch.as_tensor(T_hyp, dtype=torch.float32)
    g = torch.Generator().manual_seed(0)
    h = torch.randn(batch, hand.n_joints, 4, 7, generator=g)
    h_one = h[0].numpy()
    for enc in encoders:
        model = make_model(enc, p.name, hand, seed=0)
        out[f"{enc}/params"] = sum(q.numel() for q in model.parameters())
        out[f"{enc}/visual_tokens"] = model.n_visual_tokens
        out[f"{enc}/haptic_tokens"] = model.n_haptic_tokens
        for name, bf16 in (("fp32", False), ("bf16", True)):
            model.eval()
            out[f"{enc}/fwd_{name}_pairs_per_s"] = round(
                _median_rate(partial(_forward, model, A, B_obs, h, T_t, bf16), batch, reps, warmup), 1
            )
            model.train()
            opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
            out[f"{enc}/fwd_bwd_{name}_pairs_per_s"] = round(
                _median_rate(partial(_train_step, model, opt, A, B_obs, h, T_t, bf16), batch, reps, warmup), 1
            )
        model.eval()
        for name, bf16 in (("fp32", False), ("bf16", True)):
            frame = partial(
                model.refine,
                rgb,
                depth,
                K,
                T_hyp[0],
                h_one,
                tool,
                iterations=2,
                renderer=renderer,
                autocast=bf16,
            )
            out[f"{enc}/refine2_{name}_ms"] = round(1000.0 / _median_rate(frame, 1, 2 * reps, warmup), 2)
        out[f"{enc}/peak_rss_mb"] = round(_rss_mb(), 1)
    out["peak_rss_mb"] = round(_rss_mb(), 1)
    return out
