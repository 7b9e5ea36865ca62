"""`kinefuse bench train`: training pairs/s end to end (render, forward, backward), the share of each step
spent waiting for data, and peak memory, with 0, 1 and 2 DataLoader workers rendering pairs.

It simulates a small 640x480 dataset in a temporary folder, trains `--preset`'s KineFuse model for a few
steps per worker count, and reports the median over the steps after a warm-up (so worker start-up and the
first oneDNN kernel compilations are not counted).
"""

from __future__ import annotations

import json
import resource
import tempfile
from pathlib import Path

import numpy as np

WARMUP_STEPS = 3


def bench_train(preset: str, args) -> dict:
    from kinefuse.config import get_preset
    from kinefuse.data.generate import generate
    from kinefuse.models.precision import cpu_has_bf16
    from kinefuse.train.trainer import METRICS_FILE, TrainConfig, train

    get_preset(preset)
    quick = bool(getattr(args, "quick", False))
    steps = WARMUP_STEPS + 2 if quick else 30
    batch = 4 if quick else 32
    out: dict = {
        "preset": preset,
        "batch_size": batch,
        "steps_timed": steps - WARMUP_STEPS,
        "bf16": cpu_has_bf16(),
    }
    with tempfile.TemporaryDirectory(prefix="kinefuse-bench-train-") as tmp:
        data = Path(tmp) / "data"
        w, h = (160, 120) if quick else (640, 480)
        generate(
            data, episodes=2, frames=8 if quick else 40, val_episodes=1, width=w, height=h, progress=False
        )
        for workers in (0,) if quick else (0, 1, 2):
            run = Path(tmp) / f"run{workers}"
            cfg = TrainConfig(
                encoder="kinefuse",
                preset=preset,
                data=str(data),
                out=str(run),
                steps=steps,
                batch_size=batch,
                workers=workers,
                val_every=10**9,  # one validation, after the last step (untimed)
                val_frames=2 if quick else 64,
                ckpt_every=10**9,
                warmup_steps=1,
            )
            train(cfg, progress=False)
            rows = [json.loads(r) for r in (run / METRICS_FILE).read_text().splitlines()][WARMUP_STEPS:]
            step_s = np.array([r["step_s"] for r in rows])
            wait_s = np.array([r["wait_s"] for r in rows])
            out[f"workers{workers}/pairs_per_s"] = round(batch / float(np.median(step_s)), 1)
            out[f"workers{workers}/data_wait_share"] = round(float(wait_s.sum() / step_s.sum()), 3)
    out["peak_rss_main_MB"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    out["peak_rss_worker_MB"] = round(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024, 1)
    return out
