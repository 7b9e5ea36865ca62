"""Qualitative strips (paper Fig. "Qualitative tracking comparison"): each model's contour and axes at its
estimated pose drawn over the observed (occluded) image at a few tracking steps, one row per model."""

from __future__ import annotations

from itertools import islice
from pathlib import Path

import numpy as np

from kinefuse.data.show import COLOURS, draw_pose


def qualitative_strips(
    runs: dict[str, Path],
    data: Path,
    out_png: Path,
    ratio: float = 0.3,
    steps=(0, 10, 20, 35),
    episode: int = 0,
) -> dict:
    """Track one held-out episode with each run at `ratio` synthetic occlusion and draw the strips.

    Returns {model: {step: (pos_cm, ang_deg)}} for the drawn steps.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from kinefuse.data.augment import EVAL_SEED, occluded_frames
    from kinefuse.data.dataset import FrameDataset, episode_frames
    from kinefuse.eval.evaluate import _step_fn
    from kinefuse.eval.sequential import track_sequence
    from kinefuse.models.checkpoint import load_run
    from kinefuse.objects import config_tool

    test = FrameDataset(data, split="test")
    clean = [e for e in test.episodes if not e.get("occluded", False)] or test.episodes
    ep = clean[min(episode, len(clean) - 1)]
    n = max(steps) + 1
    frames = list(
        occluded_frames(
            islice(episode_frames(Path(ep["path"])), n), ratio, EVAL_SEED, min(episode, len(clean) - 1)
        )
    )
    steps = [s for s in steps if s < len(frames)]
    results, errors = {}, {}
    for name, run in runs.items():
        model, config = load_run(run)
        tool = config_tool(config, f"{run}/config.json")
        res = track_sequence(_step_fn(model, tool), frames, tool.model_points, tool.symmetry, tool.axis)
        results[name] = res
        errors[name] = {
            int(s): (round(float(res.pos_cm[s]), 2), round(float(res.ang_deg[s]), 1)) for s in steps
        }
    fig, axs = plt.subplots(len(runs), len(steps), figsize=(3.2 * len(steps), 2.6 * len(runs)), squeeze=False)
    for r, (name, res) in enumerate(results.items()):
        for c, s in enumerate(steps):
            fr = frames[s]
            img = fr["rgb"].copy()
            draw_pose(img, fr["K"], res.T_gt[s], tool, COLOURS["truth"])
            draw_pose(img, fr["K"], res.T_est[s], tool, COLOURS.get(name, (255, 200, 0)), 2)
            box = np.argwhere(fr["mask"] > 0)
            if box.size:  # zoom on the tool
                (v0, u0), (v1, u1) = box.min(0), box.max(0)
                pad = max(v1 - v0, u1 - u0) // 2 + 20
                cv, cu = (v0 + v1) // 2, (u0 + u1) // 2
                img = img[max(cv - pad, 0) : cv + pad, max(cu - pad, 0) : cu + pad]
            ax = axs[r, c]
            ax.imshow(img)
            ax.set_xticks([]), ax.set_yticks([])
            pos, ang = errors[name][s]
            ax.set_title(f"{name} step {s}: {pos:.1f} cm, {ang:.0f}°", fontsize=8)
    fig.suptitle(f"{ratio:.0%} synthetic occlusion; white = ground truth", fontsize=9)
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return errors
