"""Evaluation of one trained model (paper section IV-B): per-frame refinement and sequential tracking.

- Per-frame: held-out frames, each refined (two iterations) from a hypothesis perturbed as in training,
  drawn from a fixed seed so every model is scored on the same hypotheses; per occlusion ratio.
- Sequential: held-out episodes tracked open loop from the ground truth on frame 0
  (`kinefuse.eval.sequential`), with the same seeded synthetic occlusion for every model.

Errors: position (cm), angular (deg, symmetry-aware), ADD and ADD-S (cm), ADD-S AUC (0-10 cm, %).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from kinefuse.data.augment import eval_occlusion_rng, occlude_frame
from kinefuse.errors import InputError
from kinefuse.eval.metrics import (
    add_auc,
    add_cm,
    adds_cm,
    angular_error_deg,
    axis_error_deg,
    position_error_cm,
    roll_error_deg,
)
from kinefuse.eval.sequential import occluded_frames, track_sequence
from kinefuse.geometry.se3 import perturb_pose

DEFAULT_OCCLUSION = (0.0, 0.1, 0.3, 0.5, 0.7, 0.9)
EVAL_SEED = 0  # hypotheses and occlusion masks: the same for every model


def load_run(run_dir: str | Path):
    """Rebuild a trained refiner from its run folder (config.json, model.safetensors): (model, config)."""
    from kinefuse.models import RefinerConfig, model_from_config
    from kinefuse.train.checkpoint import load_config, load_weights

    config = load_config(run_dir)
    if "model" not in config:
        raise InputError(f"--run {run_dir}: config.json has no model section (a stage-1 haptic run?)")
    if config.get("stage") == "haptic":
        raise InputError(f"--run {run_dir}: a stage-1 (haptic-only) run cannot refine poses")
    model = model_from_config(RefinerConfig.from_dict(config["model"]))
    load_weights(run_dir, model)
    model.eval()
    return model, config


def _summary(pos, ang, add, adds, axis=None, roll=None) -> dict:
    """Mean errors; `ang_deg` is the geodesic angle, `axis_deg` the long-axis angle and `roll_deg` the roll
    about the axis (both when given)."""
    pos, ang, add, adds = (np.asarray(x, dtype=np.float64) for x in (pos, ang, add, adds))
    out = {
        "pos_cm": float(pos.mean()),
        "ang_deg": float(ang.mean()),
        "add_cm": float(add.mean()),
        "adds_cm": float(adds.mean()),
        "adds_auc": float(add_auc(adds)),
        "n": int(pos.size),
    }
    for key, x in (("axis_deg", axis), ("roll_deg", roll)):
        if x is not None:
            out[key] = float(np.mean(x))
    return out


def _score(E: np.ndarray, G: np.ndarray, tool) -> dict:
    """_summary of estimates E against ground truths G (both N,4,4) for `tool`."""
    return _summary(
        position_error_cm(E, G),
        angular_error_deg(E, G, tool.symmetry, tool.axis),
        add_cm(E, G, tool.model_points),
        adds_cm(E, G, tool.model_points),
        axis_error_deg(E, G, tool.axis),
        roll_error_deg(E, G, tool.axis),
    )


def _step_fn(model, tool, zero_modalities=(), bf16: bool = False):
    """One tracking step: two refinement iterations from T_hyp; a diverged refinement (non-finite, or the
    centre behind the camera, where nothing can be rendered) keeps T_hyp, as the Tracker does."""
    from kinefuse.models.crops import renderable

    def step(frame: dict, T_hyp: np.ndarray) -> np.ndarray:
        haptics = frame["haptics"] if model.uses_haptics else None
        poses = model.refine(
            frame["rgb"],
            frame["depth"],
            frame["K"],
            T_hyp,
            haptics,
            tool,
            iterations=2,
            zero_modalities=zero_modalities,
            autocast=bf16,
        )
        return poses[-1] if renderable(poses[-1]) else T_hyp

    return step


def _perframe_hypotheses(frames, n_frames: int):
    """(frame dict, T_gt, T_hyp) for up to n_frames evenly spaced frames; frame i's hypothesis is drawn from a
    generator seeded by (EVAL_SEED, i), so every model and ratio gets the same one."""
    idx = np.unique(np.linspace(0, len(frames) - 1, min(n_frames, len(frames))).astype(int))
    for i in idx:
        fr = {k: v.numpy() if isinstance(v, torch.Tensor) else v for k, v in frames[int(i)].items()}
        T_gt = fr["T_cam_obj"].astype(np.float64)
        g = torch.Generator().manual_seed(EVAL_SEED * 1_000_003 + int(i))
        T0 = perturb_pose(torch.as_tensor(T_gt), (1.0, 10.0), (0.002, 0.010), g).numpy()
        yield fr, T_gt, T0


def perframe_components(model, frames, tool, n_frames: int = 64, zero_modalities=(), progress=False) -> dict:
    """Which part of one refinement iteration helps: the per-frame hypotheses (no occlusion) scored unrefined,
    refined once, refined with the predicted rotation inverted or applied in the object frame instead of the
    camera frame, and with the predicted translation only (the hypothesis rotation kept).

    A rotation head that learned nothing makes "refined" worse in angle than "hypothesis" and no convention
    better; a convention bug shows as "rotation_inverted" or "rotation_object_frame" beating "refined".
    """
    from tqdm import tqdm

    keys = ("hypothesis", "refined", "rotation_inverted", "rotation_object_frame", "translation_only")
    est = {k: [] for k in keys}
    gt = []
    for fr, T_gt, T0 in tqdm(
        _perframe_hypotheses(frames, n_frames),
        total=min(n_frames, len(frames)),
        desc="components",
        disable=not progress,
        leave=False,
    ):
        haptics = fr["haptics"] if model.uses_haptics else None
        T1 = model.refine(
            fr["rgb"], fr["depth"], fr["K"], T0, haptics, tool, iterations=1, zero_modalities=zero_modalities
        )[0]
        dR = T1[:3, :3] @ T0[:3, :3].T  # the update as applied: camera axes, about the object centre
        for k, R in (
            ("hypothesis", T0[:3, :3]),
            ("refined", T1[:3, :3]),
            ("rotation_inverted", dR.T @ T0[:3, :3]),
            ("rotation_object_frame", T0[:3, :3] @ dR),
            ("translation_only", T0[:3, :3]),
        ):
            T = np.eye(4)
            T[:3, :3] = R
            T[:3, 3] = T0[:3, 3] if k == "hypothesis" else T1[:3, 3]
            est[k].append(T)
        gt.append(T_gt)
    G = np.stack(gt)
    return {k: _score(np.stack(v), G, tool) for k, v in est.items()}


def perframe(
    model,
    frames,
    tool,
    ratios=DEFAULT_OCCLUSION,
    n_frames: int = 200,
    zero_modalities=(),
    bf16: bool = False,
    progress: bool = False,
) -> dict:
    """Per-frame refinement errors per occlusion ratio on up to `n_frames` frames of a FrameDataset.

    Frame i's hypothesis comes from a generator seeded by (EVAL_SEED, i): the same at every ratio and for
    every model. Each frame is read once for all ratios. The entry "hypothesis" scores the unrefined
    hypotheses: the bar a refiner has to beat.
    """
    from tqdm import tqdm

    step = _step_fn(model, tool, zero_modalities, bf16)
    est = {r: [] for r in ratios}
    gt, hyp = [], []
    for fr, T_gt, T0 in tqdm(
        _perframe_hypotheses(frames, n_frames),
        total=min(n_frames, len(frames)),
        desc="per-frame",
        disable=not progress,
        leave=False,
    ):
        gt.append(T_gt)
        hyp.append(T0)
        for ratio in ratios:
            rng = eval_occlusion_rng(EVAL_SEED, int(fr["episode_index"]), int(fr["frame"]), ratio)
            rgb, depth, _ = occlude_frame(fr["rgb"], fr["depth"], fr["mask"], ratio, rng)
            est[ratio].append(step({**fr, "rgb": rgb, "depth": depth}, T0))
    G = np.stack(gt)
    out = {}
    for ratio, E in [("hypothesis", np.stack(hyp))] + [(r, np.stack(est[r])) for r in ratios]:
        key = ratio if isinstance(ratio, str) else f"{ratio:.1f}"
        out[key] = _score(E, G, tool)
    return out


def episode_frames(path: Path, tau: int = 4):
    """Frames of one episode file as numpy dicts (rgb, depth, mask, K, T_cam_obj, haptics), read lazily."""
    from kinefuse.data import schema as S
    from kinefuse.data.haptics import haptic_tensors
    from kinefuse.data.io import EpisodeReader

    with EpisodeReader(path) as r:
        low = r.lowdim()
        haptics = haptic_tensors(low, tau=tau)
        for t in range(r.n_frames):
            yield {
                "rgb": r.image(S.RGB, t),
                "depth": r.image(S.DEPTH, t),
                "mask": r.image(S.MASK, t),
                "K": r.K,
                "T_cam_obj": low[S.T_CAM_OBJ][t],
                "haptics": haptics[t],
                "frame": t,
            }


def sequential(
    model,
    episodes: list[dict],
    tool,
    ratios=DEFAULT_OCCLUSION,
    zero_modalities=(),
    bf16: bool = False,
    progress: bool = False,
    max_frames: int | None = None,
) -> dict:
    """Open-loop tracking of every episode per occlusion ratio; errors averaged over frames and episodes.

    Args:
        episodes: manifest records (dicts with `path`) of the held-out episodes.
        max_frames: track only the first frames of each episode (tests).

    Returns:
        {ratio: {pos_cm, ang_deg, add_cm, adds_cm, adds_auc, n, diverged_share, diverged_at (list, None =
        never), curve_pos_cm, curve_ang_deg (mean error per step)}}.
    """
    from itertools import islice

    from tqdm import tqdm

    step = _step_fn(model, tool, zero_modalities, bf16)
    per_ratio: dict[float, list] = {r: [] for r in ratios}
    for k, ep in enumerate(tqdm(episodes, desc="sequential", disable=not progress, leave=False)):
        frames = list(islice(episode_frames(Path(ep["path"])), max_frames))  # decoded once for every ratio
        for ratio in ratios:
            occluded = occluded_frames(frames, ratio, EVAL_SEED, k)
            per_ratio[ratio].append(
                track_sequence(step, occluded, tool.model_points, tool.symmetry, tool.axis)
            )
    out = {}
    for ratio, results in per_ratio.items():
        T = min(len(r.pos_cm) for r in results)
        errors = (
            np.concatenate([getattr(r, a) for r in results])
            for a in ("pos_cm", "ang_deg", "add_cm", "adds_cm", "axis_deg", "roll_deg")
        )
        summary = _summary(*errors)
        diverged = [r.diverged_at for r in results]
        summary.update(
            diverged_share=float(np.mean([d is not None for d in diverged])),
            diverged_at=diverged,
            curve_pos_cm=np.mean([r.pos_cm[:T] for r in results], axis=0).round(4).tolist(),
            curve_ang_deg=np.mean([r.ang_deg[:T] for r in results], axis=0).round(3).tolist(),
            curve_axis_deg=np.mean([r.axis_deg[:T] for r in results], axis=0).round(3).tolist(),
        )
        out[f"{ratio:.1f}"] = summary
    return out
