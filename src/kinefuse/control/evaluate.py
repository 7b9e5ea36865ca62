"""Success of the fixed policy under a pose source; the noise-tolerance grid and its plot.

Every pose source is evaluated on the same episodes: seed s, episode e starts from `episode_seed(s, e)`, so
the scenes, grasps and targets are identical across sources (paired comparison). The policy acts
deterministically (the mean action).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kinefuse.control.env import MAX_STEPS
from kinefuse.errors import InputError

EVAL_SEED_BASE = 1_000_000  # episode seeds of evaluations; training resets draw from other generators
TOLERANCE_CM = (0.0, 1.0, 2.0, 4.0, 8.0)
TOLERANCE_DEG = (0.0, 10.0, 20.0, 40.0, 80.0)


def episode_seed(seed: int, episode: int) -> int:
    return EVAL_SEED_BASE + 1000 * int(seed) + int(episode)


def _summary(per_seed: list[list[dict]]) -> dict:
    means = [float(np.mean([r["successes"] for r in eps])) for eps in per_seed]
    flat = [r for eps in per_seed for r in eps]
    return {
        "successes_mean": float(np.mean(means)),
        "successes_std": float(np.std(means)),
        "per_seed": means,
        "lost_share": float(np.mean([r["lost"] for r in flat])),
        "pose_error_cm": float(np.mean([r["pose_error_cm"] for r in flat])),
        "pose_error_deg": float(np.mean([r["pose_error_deg"] for r in flat])),
        "episodes": per_seed,
    }


def evaluate_source(
    policy,
    pose_source: str | list[str],
    occlusion: float = 0.0,
    episodes: int = 5,
    seeds: int | list[int] = 3,
    max_steps: int = MAX_STEPS,
    image_size: tuple[int, int] = (640, 480),
    progress: bool = True,
    tool=None,
    hand=None,
) -> dict:
    """Mean successes per episode of `policy` with `pose_source`, mean +- std over seeds.

    Args:
        policy: from `kinefuse.control.policy.load_policy`.
        pose_source: a spec ("gt", "noise:CM,DEG", "tracker:CKPT"), or one spec per seed (e.g. the tracker
            of each training seed).
        occlusion: synthetic occlusion ratio (tracker sources).
        episodes: episodes per seed. seeds: how many seeds (0..n-1) or the list of seeds.
        max_steps: control steps per episode (300).
        tool: the environment's tool (`ToolTipReorientEnv`'s `tool`: a name, a mesh file, a record or a
            Tool); None = the tracker checkpoint's (its config.json) for a "tracker:" source, else the pencil.
        hand: the environment's HandSpec; None = the tracker checkpoint's for a "tracker:" source, else ours.
            The policy must have been trained for it (`kinefuse.control.policy.check_policy_env`).
    """
    from tqdm import tqdm

    from kinefuse.control.env import ToolTipReorientEnv
    from kinefuse.control.policy import check_policy_env, rollout

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise InputError(f"--episodes {episodes!r}: need at least 1")
    seed_list = list(range(seeds)) if isinstance(seeds, int) else [int(s) for s in seeds]
    if not seed_list:
        raise InputError("--seeds: need at least 1")
    specs = [pose_source] * len(seed_list) if isinstance(pose_source, str) else list(pose_source)
    if len(specs) != len(seed_list):
        raise InputError(f"pose_source: {len(specs)} specs for {len(seed_list)} seeds")
    from kinefuse.control.pose_sources import make_pose_source, tracker_records

    # built once per spec (a tracker is loaded once), so a bad spec fails before any progress output
    sources = {spec: make_pose_source(spec, occlusion) for spec in dict.fromkeys(specs)}
    scenes = {spec: _env_scene(sources[spec], tool, hand, tracker_records) for spec in sources}
    per_seed = []
    bar = tqdm(
        total=len(seed_list) * episodes,
        desc=f"manip {specs[0]} occ {occlusion:.0%}",
        disable=not progress,
        leave=False,
    )
    for seed, spec in zip(seed_list, specs, strict=True):
        env_tool, env_hand = scenes[spec]
        env = ToolTipReorientEnv(
            sources[spec],
            tool=env_tool,
            max_steps=max_steps,
            image_size=image_size,
            privileged=getattr(policy, "kinefuse_privileged", False),
            hand=env_hand,
        )
        try:
            check_policy_env(policy, env)
            eps = []
            for e in range(episodes):
                eps.append(rollout(policy, env, episode_seed(seed, e)))
                bar.update()
            per_seed.append(eps)
        finally:
            env.close()
    bar.close()
    out = _summary(per_seed)
    out.update(pose_source=specs, occlusion=float(occlusion), seeds=seed_list, max_steps=max_steps)
    return out


def _env_scene(source, tool, hand, tracker_records) -> tuple:
    """(tool, hand) of the environment for one pose source: the ones given, else a tracker checkpoint's."""
    rec = tracker_records(source)
    if rec is not None:
        from kinefuse.hand import hand_from_record

        tool = rec[0] if tool is None else tool
        if hand is None:
            hand = hand_from_record(rec[1], f"{source.checkpoint}/config.json")
    return ("pencil" if tool is None else tool), hand


def tolerance_grid(
    policy,
    cms=TOLERANCE_CM,
    degs=TOLERANCE_DEG,
    episodes: int = 4,
    seeds: int = 1,
    max_steps: int = MAX_STEPS,
    progress: bool = True,
) -> dict:
    """Successes per episode with ground truth plus a persistent error of (cm, deg), on a grid."""
    from tqdm import tqdm

    grid = np.zeros((len(cms), len(degs)))
    cells = [(i, j) for i in range(len(cms)) for j in range(len(degs))]
    for i, j in tqdm(cells, desc="tolerance", disable=not progress, leave=False):
        spec = "gt" if cms[i] == 0 and degs[j] == 0 else f"noise:{cms[i]:g},{degs[j]:g}"
        r = evaluate_source(policy, spec, 0.0, episodes, seeds, max_steps, progress=False)
        grid[i, j] = r["successes_mean"]
    return {
        "cm": list(cms),
        "deg": list(degs),
        "successes": grid.tolist(),
        "episodes": episodes,
        "seeds": seeds,
    }


def plot_tolerance(tol: dict, out: str | Path, points: dict[str, tuple[float, float]] | None = None) -> Path:
    """Heat map of successes over (position, orientation) error, with each tracker's mean error marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from kinefuse.fileio import atomic_output

    cms, degs = np.array(tol["cm"]), np.array(tol["deg"])
    S = np.array(tol["successes"])
    fig, ax = plt.subplots(figsize=(5.6, 4.4))
    xi, yi = np.arange(len(degs)), np.arange(len(cms))
    im = ax.imshow(S, origin="lower", cmap="viridis", aspect="auto")
    for i in yi:
        for j in xi:
            ax.text(
                j, i, f"{S[i, j]:.1f}", ha="center", va="center", color="w" if S[i, j] < S.max() / 2 else "k"
            )
    ax.set_xticks(xi, [f"{d:g}" for d in degs])
    ax.set_yticks(yi, [f"{c:g}" for c in cms])
    ax.set(xlabel="injected orientation error (deg)", ylabel="injected position error (cm)")
    ax.set_title("successes / episode under pose error", fontsize=10)
    fig.colorbar(im, ax=ax, label="successes / episode")

    def to_axis(v, grid):  # piecewise-linear position of value v on the grid's index axis
        return float(
            np.interp(
                v,
                grid,
                np.arange(len(grid)),
                right=len(grid) - 1 + (v - grid[-1]) / max(grid[-1] - grid[-2], 1e-9),
            )
        )

    for k, (name, (cm, deg)) in enumerate((points or {}).items()):
        x, y = to_axis(deg, degs), to_axis(cm, cms)
        ax.plot(x, y, marker="os^Dv"[k % 5], color="r", ms=8, mec="w", ls="")
        ax.annotate(
            f"{name} ({cm:.1f} cm, {deg:.0f}°)",
            (x, y),
            textcoords="offset points",
            xytext=(-150, 14 - 14 * k),  # one label line per tracker, left of the markers
            color="r",
            fontsize=8,
            arrowprops={"arrowstyle": "-", "color": "r", "lw": 0.5},
        )
    ax.set_xlim(-0.5, len(degs) - 0.5)
    ax.set_ylim(-0.5, len(cms) - 0.5)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(out) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return out
