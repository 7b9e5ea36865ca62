"""`kinefuse bench manip [--json] [--quick]`: how fast the reorientation environment runs.

- gt: control steps/s of ToolTipReorient-v0 with ground-truth poses and random actions, one process (the PPO
  training loop runs `--envs` of these in parallel, plus the policy update);
- reset: ms per reset (new scene, grasp, release, first target);
- train: environment steps/s of PPO training itself (`--envs` 4 subprocess environments, policy updates
  included), warm-started from the shipped policy so that it succeeds and draws new targets as in late
  training; measured between the first and the last of the rollouts, so the subprocesses' start is excluded;
- tracker: ms per control step with the shipped KineFuse tracker in the loop (640x480 render, depth model,
  the tracker's default refinement passes: its calibration's, 1), i.e. the cost of one closed-loop
  evaluation step.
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
    out.update(_bench_training(quick))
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


def _bench_training(quick: bool) -> dict:
    import tempfile
    from pathlib import Path

    from kinefuse.control.policy import PPOConfig, train_policy

    n_envs, n_steps, rollouts = (2, 32, 2) if quick else (4, 1024, 4)  # training's own rollout size
    cfg = PPOConfig(
        timesteps=n_envs * n_steps * rollouts,
        n_envs=n_envs,
        n_steps=n_steps,
        batch_size=min(512, n_envs * n_steps),
        init="reorient-cpu",
        checkpoint_every=10**9,
    )
    with tempfile.TemporaryDirectory() as tmp:
        m = train_policy(Path(tmp) / "p", cfg, log=lambda *_: None)
    return {
        "train_envs": n_envs,
        "train_steps_per_s": m["train_steps_per_s"],
        "train_successes_per_episode": m["final_successes_mean"],
    }
