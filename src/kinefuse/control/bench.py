"""`kinefuse bench manip [--json] [--quick]`: how fast the reorientation environment runs.

- gt: control steps/s of ToolTipReorient-v0 with ground-truth poses and random actions, one process (the PPO
  training loop runs `--envs` of these in parallel, plus the policy update);
- reset: ms per reset (new scene, grasp, release, first target);
- tracker: ms per control step with the shipped KineFuse tracker in the loop (640x480 render, depth model,
  two refinement iterations), i.e. the cost of one closed-loop evaluation step.
"""

from __future__ import annotations

import os
import time

import numpy as np


def bench_manip(preset: str, args) -> dict:
    import torch

    from kinefuse.control.env import ToolTipReorientEnv

    quick = bool(getattr(args, "quick", False))
    n_steps, n_resets, n_track = (60, 2, 5) if quick else (3000, 10, 100)
    rng = np.random.default_rng(0)
    out = {"load_average_1min": round(os.getloadavg()[0], 2), "threads": torch.get_num_threads()}
    env = ToolTipReorientEnv("gt")
    env.reset(seed=0)
    t0 = time.perf_counter()
    for k in range(n_resets):
        env.reset(seed=1 + k)
    out["reset_ms"] = round(1000 * (time.perf_counter() - t0) / n_resets, 1)
    done, t0 = 0, time.perf_counter()
    while done < n_steps:
        _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 16))
        done += 1
        if term or trunc:
            env.reset()
    out["gt_steps_per_s"] = round(done / (time.perf_counter() - t0), 1)
    env.close()
    size = (160, 120) if quick else (640, 480)
    env = ToolTipReorientEnv("tracker:kinefuse-cpu", image_size=size)
    env.reset(seed=0)
    lat = []
    for _ in range(n_track):
        t0 = time.perf_counter()
        _, _, term, trunc, _ = env.step(np.zeros(16))
        lat.append(1000 * (time.perf_counter() - t0))
        if term or trunc:
            env.reset()
    env.close()
    out["tracker_image"] = f"{size[0]}x{size[1]}"
    out["tracker_step_ms_median"] = round(float(np.median(lat)), 1)
    out["tracker_steps_per_s"] = round(1000 / float(np.median(lat)), 1)
    return out
