"""Calibrate a checkpoint's tracking confidence on validation episodes and store it as RUN/tracking.json.

    kinefuse calibrate RUN --data DATASET [--episodes 3] [--every 3] [--iterations 1]
        [--diverged-data DATASET2 [--diverged-episodes 40]]

For every `--every`-th frame of the first `--episodes` validation episodes, at a seeded synthetic occlusion of
0, 0.3 or 0.5 of the tool, hypotheses around the true pose (small, medium, large and very large
perturbations) are refined as the tracker refines one update (`--iterations` passes, default 1: camera rate
on a laptop CPU; the paper's protocol is 2). The count is stored: it becomes the tracker's default for the
checkpoint, since the features of the last pass differ with it. The
features of the last pass (`kinefuse.track.confidence.crop_signals`) and the final pose's error give the
samples: "good" = position error <= 2 cm and long-axis angle <= 20 deg. A logistic model of the features is
fitted (the score) and the thresholds chosen: `lost` maximises the F1 of "lost" against "not good", `ok` is
the lowest score at or above it whose "ok" updates are >= 98 % good. tracking.json keeps the AUROC and the
precision and recall at the thresholds (`info`). It also keeps the grasp prior (`palm_axis_prior`): the
tool's long axis in the palm frame, where the episodes agree on its sign; and the hand bound
(`hand_bound`): an estimate farther from the fingertips' centroid than the true centre ever was, plus the
lost tolerance, is "lost" (`kinefuse.track.confidence`); and the contact bound (`contact_max_cm`): the lost
tolerance, where the true poses' surfaces are within it of a contacting fingertip on >= 99 % of the
episodes' contact frames; and the flip bound (`flip_bound`): an estimate more than 135 deg from the grasp
prior, i.e. within the 45 deg divergence tolerance of the tool turned end for end, is "lost", where the true
long axis stays within that of the prior on >= 99 % of the episodes' frames.

With `--diverged-data`, the divergence model of the status (`kinefuse.track.confidence.DivergedModel`) is
fitted on the tracker's own updates: the validation episodes of that dataset (other episodes than the
score's; a dataset generated for it) tracked as shipped (registered first pose, recovery on) at 50 % and 70 %
synthetic occlusion, every update's crop and hand features against whether it diverged (> 5 cm or 45 deg).
Its threshold maximises the F1 of the status's "lost" (the hand rules, or a score in (0, ok) with P(diverged)
at or above it) against divergence on those updates. Samples drawn around the true pose do not do: their
errors are not the tracker's (docs/tracking.md).

A pose flipped end for end is not among the samples: its silhouette and depth are those of the right pose,
so no per-update score separates the two (measured: AUROC 0.75 with flips, 0.95 without); registration
resolves it by comparing the pose with its flip (`kinefuse.track.register`).
"""

from __future__ import annotations

import time
from itertools import islice
from pathlib import Path

import numpy as np

from kinefuse.track.confidence import (
    DIVERGED_AXIS_DEG,
    DIVERGED_POS_CM,
    LOST_AXIS_DEG,
    LOST_POS_CM,
    Calibration,
    auroc,
    fit_logistic,
    save_calibration,
)

# (rotation deg range, translation m range) of the calibration hypotheses
PERTURBATIONS = (
    ((0.0, 5.0), (0.0, 0.005)),
    ((5.0, 15.0), (0.005, 0.015)),
    ((15.0, 35.0), (0.015, 0.04)),
    ((35.0, 90.0), (0.04, 0.10)),
)
OCCLUSIONS = (0.0, 0.3, 0.5)
DIVERGED_OCCLUSIONS = (0.5, 0.7)  # the tracking runs of the divergence model
MIN_DIVERGED = 20  # diverged updates needed to fit it
OK_PRECISION = 0.98
CONTACT_AGREE = 0.99  # share of true contact frames that must pass the contact rule for it to be on
FLIP_MIN_DEG = 180.0 - DIVERGED_AXIS_DEG  # the reversed grasp axis within the divergence tolerance
FLIP_AGREE = 0.99  # share of true frames that must pass the flip rule for it to be on


def is_good(E: np.ndarray, G: np.ndarray, tool) -> np.ndarray:
    """Estimates within the lost tolerance (position <= 2 cm and long-axis angle <= 20 deg): N bool."""
    from kinefuse.geometry.metrics import axis_error_deg, position_error_cm

    return (position_error_cm(E, G) <= LOST_POS_CM) & (axis_error_deg(E, G, tool.axis) <= LOST_AXIS_DEG)


def hypotheses_around(G: np.ndarray, seed: int) -> np.ndarray:
    """One hypothesis per entry of PERTURBATIONS around the true pose G (seeded): (len, 4, 4)."""
    import torch

    from kinefuse.geometry.se3 import perturb_pose

    g = torch.Generator().manual_seed(seed)
    out = []
    for p in PERTURBATIONS:
        T = perturb_pose(torch.as_tensor(G), p[0], p[1], g).numpy()
        T[2, 3] = max(T[2, 3], 0.05)
        out.append(T)
    return np.stack(out)


def is_diverged(E: np.ndarray, G: np.ndarray, tool) -> np.ndarray:
    """Estimates off by more than 5 cm or 45 deg (long axis), issue 14's loss of track: N bool."""
    from kinefuse.geometry.metrics import axis_error_deg, position_error_cm

    return (position_error_cm(E, G) > DIVERGED_POS_CM) | (axis_error_deg(E, G, tool.axis) > DIVERGED_AXIS_DEG)


def tracking_samples(
    make_tracker, episodes: list[dict], occlusions=DIVERGED_OCCLUSIONS, max_frames=None, progress=False
):
    """Every update of the tracker on the episodes at each occlusion (`kinefuse evaluate`'s masks), tracked
    as shipped: `reset(None)`, recovery on. `make_tracker(K, T_cam_palm)`: a fresh Tracker. Returns {"X": the
    reported poses' crop features N,F, "hand": their hand features N,4, "score": N, "hand_lost": N bool
    (the hand alone makes it "lost": `StatusJudge.hand_lost`), "diverged": N bool}. `progress`: a progress
    bar over the episodes."""
    from tqdm import tqdm

    from kinefuse.data.augment import EVAL_SEED, occluded_frames
    from kinefuse.data.dataset import episode_frames
    from kinefuse.data.io import EpisodeReader
    from kinefuse.track.confidence import FEATURES, hand_features
    from kinefuse.track.step import haptic_record

    out: dict[str, list] = {k: [] for k in ("X", "hand", "score", "hand_lost", "diverged")}
    for k, ep in enumerate(tqdm(episodes, desc="divergence: tracking", disable=not progress, leave=False)):
        frames = list(islice(episode_frames(Path(ep["path"])), max_frames))
        with EpisodeReader(Path(ep["path"])) as r:
            T_cam_palm = r.T_cam_palm
        for ratio in occlusions:
            trk = make_tracker(frames[0]["K"], T_cam_palm)
            trk.reset(None)
            for t, fr in enumerate(occluded_frames(frames, ratio, EVAL_SEED, k)):
                res = trk.update(fr["rgb"], fr["depth"], haptic_record(fr["haptics"]), t / 30.0)
                T = res.T_cam_obj[None]
                f = trk._features if trk._features is not None else np.zeros((1, len(FEATURES)))
                checks, g = trk.handcheck.check(trk._frame, T, trk.T_cam_palm)
                out["X"].append(f[0])
                out["hand"].append(hand_features(*g)[0])
                out["score"].append(res.score)
                out["hand_lost"].append(trk.judge.hand_lost(*checks))
                out["diverged"].append(is_diverged(T, fr["T_cam_obj"][None], trk.tool)[0])
    return {k: np.asarray(v) for k, v in out.items()}


def fit_diverged(S: dict, ok: float):
    """(`DivergedModel`, info) fitted on `tracking_samples`: the logistic model of P(diverged), and the
    threshold that maximises the F1 of the status's "lost" (`hand_lost`, or 0 < score < ok with P(diverged)
    at or above it) against divergence. None (with the reason in info) where fewer than
    `MIN_DIVERGED` updates diverged: nothing to learn a loss of track from (more, or harder, episodes)."""
    from kinefuse.track.confidence import DivergedModel

    y = S["diverged"].astype(bool)
    if y.sum() < MIN_DIVERGED:
        why = f"{int(y.sum())} of {len(y)} updates diverged (< {MIN_DIVERGED}): no divergence model"
        return None, {"updates": int(len(y)), "diverged_updates": int(y.sum()), "skipped": why}
    w, b = fit_logistic(np.concatenate((S["X"], S["hand"]), 1), y)
    model = DivergedModel(w.tolist(), b, 1.0)
    p = model.p(S["X"], S["hand"])
    open_ = (S["score"] > 0) & (S["score"] < ok)
    best = (-1.0, 1.0, 0.0, 0.0)
    for t in np.unique(p[open_ & y]) if (open_ & y).any() else ():
        flag = S["hand_lost"] | (open_ & (p >= t))
        tp = int(np.sum(flag & y))
        prec, rec = tp / max(int(flag.sum()), 1), tp / max(int(y.sum()), 1)
        f1 = 2 * prec * rec / max(prec + rec, 1e-12)
        if f1 > best[0]:
            best = (f1, float(t), prec, rec)
    model.threshold = best[1]
    info = {"updates": int(len(y)), "diverged_updates": int(y.sum()), "auroc": auroc(p[y], p[~y])}
    info.update(lost_precision=best[2], lost_recall=best[3])
    return model, info


def collect(tracker, episodes: list[dict], every: int = 3, max_frames: int | None = None, seed: int = 0):
    """Samples (features N,F, good N bool, kind N int: the PERTURBATIONS index) from the episodes."""
    from kinefuse.data.augment import eval_occlusion_rng, occlude_frame
    from kinefuse.data.dataset import episode_frames

    X, y, kind = [], [], []
    for k, ep in enumerate(episodes):
        for t, fr in enumerate(islice(episode_frames(Path(ep["path"])), max_frames)):
            if t % every:
                continue
            ratio = OCCLUSIONS[(k + t // every) % len(OCCLUSIONS)]
            rgb, depth = fr["rgb"], fr["depth"]
            if ratio > 0:
                rng = eval_occlusion_rng(seed, k, t, ratio)
                rgb, depth, _ = occlude_frame(rgb, depth, fr["mask"], ratio, rng)
            G = fr["T_cam_obj"].astype(np.float64)
            H = hypotheses_around(G, seed * 1_000_003 + k * 1009 + t)
            window = fr["haptics"] if tracker.model.uses_haptics else None
            P = tracker._refine_batch(rgb, depth, window, H, tracker.iterations)
            X.append(tracker.tap.features())
            y.append(is_good(P, np.broadcast_to(G, P.shape), tracker.tool))
            kind.append(np.arange(len(H)))
    return np.concatenate(X), np.concatenate(y), np.concatenate(kind)


def _palm_axes(episodes: list[dict]) -> np.ndarray:
    """The tool's true long axis in the palm frame (N,3) over every frame of the episodes."""
    from kinefuse import schema as S
    from kinefuse.data.io import EpisodeReader, episode_tool

    axes = []
    for ep in episodes:
        with EpisodeReader(ep["path"]) as r:
            T = np.linalg.inv(r.T_cam_palm) @ r.lowdim()[S.T_CAM_OBJ]
            tool = episode_tool(r.attrs) if "object_name" in r.attrs else None
        a = np.asarray(tool.axis if tool is not None else (0.0, 0.0, 1.0), np.float64)
        axes.append(T[:, :3, :3] @ a)
    return np.concatenate(axes)


def palm_axis_prior(episodes: list[dict], agree: float = 0.95) -> tuple[list[float] | None, float]:
    """(grasp prior, agreement): the mean long axis of the tool in the palm frame over every frame of the
    episodes (unit), and the share of frames whose axis agrees with it in sign; the prior is None when that
    share is below `agree` (no consistent grasp)."""
    A = _palm_axes(episodes)
    m = A.mean(0)
    m /= np.linalg.norm(m)
    share = float(np.mean(A @ m > 0))
    return (m.tolist() if share >= agree else None), share


def flip_bound(episodes: list[dict], palm_axis) -> tuple[float | None, float | None]:
    """(flip_min_deg, the largest true angle): `FLIP_MIN_DEG` where the tool's true long axis lies within it
    of the grasp prior `palm_axis` on >= `FLIP_AGREE` of the episodes' frames, else None (also without a
    prior); an estimate farther from the prior is turned end for end against the grasp
    (`Calibration.flip_min_deg`)."""
    if palm_axis is None:
        return None, None
    prior = np.asarray(palm_axis, np.float64) / np.linalg.norm(palm_axis)
    A = np.degrees(np.arccos(np.clip(_palm_axes(episodes) @ prior, -1.0, 1.0)))
    return (FLIP_MIN_DEG if np.mean(A <= FLIP_MIN_DEG) >= FLIP_AGREE else None), float(A.max())


def hand_bound(episodes: list[dict], hand=None) -> tuple[float, float]:
    """(hand_max_cm, the largest true distance): the tool's true centre's largest distance (cm) from the
    fingertips' centroid over every frame of the episodes, plus the lost tolerance `LOST_POS_CM`; an estimate
    farther than that from the fingertips has left the hand (`Calibration.hand_max_cm`). `hand`: the episodes'
    HandSpec; None = the one their dataset records (`kinefuse.data.io.episodes_hand`)."""
    from kinefuse import schema as S
    from kinefuse.data.haptics import haptic_tensors
    from kinefuse.data.io import EpisodeReader, episodes_hand
    from kinefuse.track.handcheck import hand_distance_cm

    hand = hand if hand is not None else episodes_hand(episodes)
    worst = 0.0
    for ep in episodes:
        with EpisodeReader(ep["path"]) as r:
            low, T_cam_palm = r.lowdim(), r.T_cam_palm
        q = haptic_tensors(low, tau=1)[:, :, -1, 0]  # T,J joint positions
        for t, G in enumerate(low[S.T_CAM_OBJ]):
            worst = max(worst, hand_distance_cm(hand, q[t], T_cam_palm, G))
    return worst + LOST_POS_CM, worst


def contact_bound(episodes: list[dict], hand, tool, agree=CONTACT_AGREE) -> tuple[float | None, dict]:
    """(contact_max_cm, info): the lost tolerance `LOST_POS_CM` where the true pose's surface is within it
    of a contacting fingertip on >= `agree` of the episodes' frames with contact, else None (the hand's
    contact sensors do not reliably mean the tool); info: that share, the frames, the largest true gap."""
    from scipy.spatial import cKDTree

    from kinefuse import schema as S
    from kinefuse.data.haptics import haptic_tensors
    from kinefuse.data.io import EpisodeReader
    from kinefuse.track.handcheck import contact_gap_cm, contact_tips

    surface = cKDTree(np.asarray(tool.model_points, np.float64))
    gaps = []
    for ep in episodes:
        with EpisodeReader(ep["path"]) as r:
            low, T_cam_palm = r.lowdim(), r.T_cam_palm
        h = haptic_tensors(low, tau=1)[:, :, -1]  # T,J,7: joint position, velocity, contact, ...
        for t, G in enumerate(low[S.T_CAM_OBJ]):
            tips = contact_tips(hand, h[t, :, 0], h[t, :, 2], T_cam_palm)
            if tips is not None:
                gaps.append(contact_gap_cm(surface, tips, G))
    g = np.asarray(gaps)
    share = float(np.mean(g <= LOST_POS_CM)) if len(g) else float("nan")
    info = {"contact_frames": len(g), "contact_true_within_share": share}
    info["contact_true_max_gap_cm"] = float(g.max()) if len(g) else None
    return (LOST_POS_CM if len(g) and share >= agree else None), info


def thresholds(score: np.ndarray, good: np.ndarray) -> tuple[float, float, dict]:
    """(ok, lost, info) from scores and labels (see the module docstring)."""
    cands = np.unique(np.r_[score, 0.0, 1.0])
    lost_pos = ~good
    best_f1, t_lost = -1.0, 0.0
    for c in cands:
        flagged = score < c
        tp = np.sum(flagged & lost_pos)
        if tp == 0:
            continue
        p, r = tp / flagged.sum(), tp / max(lost_pos.sum(), 1)
        f1 = 2 * p * r / (p + r)
        if f1 > best_f1:
            best_f1, t_lost = f1, float(c)
    t_ok = 1.0
    for c in cands[cands >= t_lost]:
        sel = score >= c
        if sel.any() and good[sel].mean() >= OK_PRECISION:
            t_ok = float(c)
            break
    flagged = score < t_lost
    tp = int(np.sum(flagged & lost_pos))
    oks = score >= t_ok
    info = {
        "auroc_good_vs_lost": auroc(score[good], score[~good]),
        "lost_precision": tp / max(int(flagged.sum()), 1),
        "lost_recall": tp / max(int(lost_pos.sum()), 1),
        "ok_precision": float(good[oks].mean()) if oks.any() else float("nan"),
        "ok_share_of_good": float(oks[good].mean()) if good.any() else float("nan"),
        "uncertain_share": float(np.mean(~oks & ~flagged)),
    }
    return t_ok, t_lost, info


def _data_tool(run: Path, data: str | Path):
    """The tool to calibrate `run` with on `data` (its one tool): None (the run's own) when the run was
    trained on it, the data's tool for a run trained on a family of tools; data of another tool than a
    one-tool run's is an InputError (the thresholds would belong to a tool the model was not meant for)."""
    from kinefuse.data.io import dataset_tool_record
    from kinefuse.errors import InputError
    from kinefuse.models.checkpoint import load_config
    from kinefuse.objects import is_tool_family, tool_from_record, unseen_tool

    record = dataset_tool_record(data)
    config = load_config(run)
    if is_tool_family(config):
        return tool_from_record(record, f"{data}/manifest.json")
    diff = unseen_tool(config, record)
    if diff is not None:
        raise InputError(f"--data {data}: {diff}; calibrate a model on data of the tool it was trained on")
    return None


def truth_bounds(cal: Calibration, episodes: list[dict], hand, tool) -> dict:
    """Set the bounds of `cal` that come from the episodes' true poses alone (the grasp prior, the hand, the
    contact and the flip bound); returns what `info` keeps of them."""
    info = {}
    cal.palm_axis, info["palm_axis_agreement"] = palm_axis_prior(episodes)
    cal.hand_max_cm, info["hand_true_max_cm"] = hand_bound(episodes, hand)
    cal.contact_max_cm, contact_info = contact_bound(episodes, hand, tool)
    cal.flip_min_deg, info["flip_true_max_deg"] = flip_bound(episodes, cal.palm_axis)
    return {**info, **contact_info}


def calibrate(
    run: str | Path,
    data: str | Path,
    episodes: int = 3,
    every: int = 3,
    max_frames=None,
    log=print,
    iterations: int = 1,
    diverged_data: str | Path | None = None,
    diverged_episodes: int = 40,
    diverged_frames: int | None = None,
    progress: bool = False,
):
    """Fit and save the calibration of `run` on the first `episodes` validation episodes of `data`, for a
    tracker of `iterations` refinement passes per update; with `diverged_data`, the divergence model on
    the tracker's updates over its first `diverged_episodes` validation episodes (`diverged_frames` of each;
    None = all)."""
    from kinefuse.data.dataset import FrameDataset
    from kinefuse.track.confidence import DEFAULT_CALIBRATION
    from kinefuse.track.config import TrackerConfig
    from kinefuse.track.pretrained import pretrained
    from kinefuse.track.tracker import Tracker

    run = pretrained(str(run))
    eps = FrameDataset(data, split="val").episodes[:episodes]
    # the divergence model's episodes, checked before the minutes of work that precede them
    d_eps = (
        None
        if diverged_data is None
        else FrameDataset(diverged_data, split="val").episodes[:diverged_episodes]
    )
    K = None
    from kinefuse.data.io import EpisodeReader

    with EpisodeReader(eps[0]["path"]) as r:
        K = r.K
    from kinefuse.data.io import episodes_hand

    # the episodes' hand (their dataset's record); from_run refuses it for a haptic model of another hand
    hand = episodes_hand(eps)
    tool = _data_tool(run, data)
    trk = Tracker.from_run(
        run,
        K=K,
        tool=tool,
        hand=hand,
        calibration=DEFAULT_CALIBRATION,
        config=TrackerConfig(iterations=iterations),
    )
    t0 = time.perf_counter()
    X, good, kind = collect(trk, eps, every, max_frames)
    w, b = fit_logistic(X, good)
    # the options it is fitted for, the checkpoint's tracker's after: the passes of the score's samples, and
    # the shipped defaults (recovery and hand motion on) of the divergence model's tracks
    cal = Calibration(
        weights=w.tolist(),
        bias=b,
        iterations=trk.iterations,
        tracker=TrackerConfig(iterations=trk.iterations),
    )
    s = cal.score(X)
    t_ok, t_lost, info = thresholds(s, good)
    cal.ok, cal.lost = t_ok, t_lost
    info.update(
        {
            "data": str(data),
            "split": "val",
            "episodes": [Path(e["path"]).name for e in eps],
            "every": every,
            "occlusions": list(OCCLUSIONS),
            "samples": int(len(X)),
            "good_share": float(good.mean()),
            "good_share_by_perturbation": [float(good[kind == i].mean()) for i in range(len(PERTURBATIONS))],
            "iterations": trk.iterations,
            "lost_definition": f"position > {LOST_POS_CM} cm or long-axis angle > {LOST_AXIS_DEG} deg",
            "seconds": round(time.perf_counter() - t0, 1),
        }
    )
    info.update(truth_bounds(cal, eps, trk.hand, trk.tool))
    if d_eps is not None:
        t1 = time.perf_counter()

        def make_tracker(K_, T_cam_palm):
            exact = cal.tracker.replace(fold_batchnorm=False)  # the unfolded network, as kinefuse evaluate
            return Tracker.from_run(
                run, K=K_, tool=tool, hand=hand, calibration=cal, T_cam_palm=T_cam_palm, config=exact
            )

        S = tracking_samples(make_tracker, d_eps, max_frames=diverged_frames, progress=progress)
        cal.diverged, d_info = fit_diverged(S, cal.ok)
        d_info.update(data=str(diverged_data), episodes=len(d_eps), occlusions=list(DIVERGED_OCCLUSIONS))
        info["diverged_model"] = {**d_info, "seconds": round(time.perf_counter() - t1, 1)}
    cal.info = info
    path = save_calibration(run, cal)
    log(f"{path}: ok >= {t_ok:.3f}, lost < {t_lost:.3f}; " + ", ".join(f"{k} {v}" for k, v in info.items()))
    return cal
