"""Evaluation of one trained model (paper section IV-B): per-frame refinement and sequential tracking.

- Per-frame: held-out frames, each refined (two iterations) from a hypothesis perturbed as in training,
  drawn from a fixed seed so every model is scored on the same hypotheses; per occlusion ratio.
- Sequential: held-out episodes tracked by `kinefuse.Tracker` (`track_episode`), by default open loop from
  the ground truth on frame 0 (the paper's protocol, `kinefuse.eval.sequential`); optionally from a
  registered first pose (`init="register"`) and with recovery after a loss. The same seeded synthetic
  occlusion for every model.

Every step, per-frame or sequential, goes through `kinefuse.track.step.refine_step`, the Tracker's step: two
refinement iterations, the previous estimate kept when the refinement is non-finite, behind the camera or
moved more than 5 cm.

Errors: position (cm), angular (deg, symmetry-aware), ADD and ADD-S (cm), ADD-S AUC (0-10 cm, %). Sequential
results also score the Tracker's status against true divergence (`lost_precision`, `lost_recall`) and as a
controller acting on it needs (`ok_precision`, `diverged_not_ok`, `events_caught`, `false_lost`:
`kinefuse.eval.sequential.status_figures`), and where
the data hides most of the tool for a while (hidden windows, `kinefuse.data.stats.hidden_windows`) the error
at the end of each window and the frames to re-acquire after it (`kinefuse.eval.sequential.window_summary`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from kinefuse import schema as S
from kinefuse.data.augment import EVAL_SEED, eval_occlusion_rng, occlude_frame, occluded_frames
from kinefuse.data.dataset import episode_frames
from kinefuse.data.stats import hidden_windows, true_runs
from kinefuse.data.touch import touch_reader
from kinefuse.errors import InputError
from kinefuse.eval.sequential import (
    SequenceResult,
    diverged_updates,
    status_figures,
    track_sequence,
    window_errors,
    window_summary,
    within_tolerance,
)
from kinefuse.geometry.metrics import (
    add_auc,
    add_cm,
    adds_cm,
    angular_error_deg,
    axis_error_deg,
    position_error_cm,
    roll_error_deg,
)
from kinefuse.geometry.se3 import perturb_pose

DEFAULT_OCCLUSION = (0.0, 0.1, 0.3, 0.5, 0.7, 0.9)
INITS = ("truth", "register")
REGISTER_ADDS_SHARE = 0.1  # a registration succeeds within this share of the tool's diameter (ADD-S)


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


def _step_fn(model, tool, zero_modalities=(), bf16: bool = False, hand=None):
    """One refinement step from T_hyp: the Tracker's (`kinefuse.track.step.refine_step`: two iterations, T_hyp
    kept when the refinement is non-finite, behind the camera or moved more than 5 cm)."""
    from kinefuse.track.step import refine_step

    touch = touch_reader(model.uses_haptics and model.cfg.touch, tool, hand)

    def step(frame: dict, T_hyp: np.ndarray) -> np.ndarray:
        return refine_step(
            model,
            frame["rgb"],
            frame["depth"],
            frame["K"],
            T_hyp,
            frame.get("haptics"),
            tool,
            iterations=2,
            autocast=bf16,
            zero_modalities=zero_modalities,
            touch=touch(frame),
        ).T

    return step


def _perframe_hypotheses(frames, n_frames: int):
    """(frame dict, T_gt, T_hyp) for up to n_frames evenly spaced frames; frame i's hypothesis is drawn from a
    generator seeded by (EVAL_SEED, i), so every model and ratio gets the same one."""
    from kinefuse.errors import InputError

    if isinstance(n_frames, bool) or not isinstance(n_frames, int | np.integer) or n_frames < 1:
        raise InputError(f"n_frames: expected an integer >= 1, got {n_frames!r}")
    if len(frames) == 0:
        raise InputError("frames: the split holds no frames")
    idx = np.unique(np.linspace(0, len(frames) - 1, min(n_frames, len(frames))).astype(int))
    for i in idx:
        fr = {k: v.numpy() if isinstance(v, torch.Tensor) else v for k, v in frames[int(i)].items()}
        T_gt = fr["T_cam_obj"].astype(np.float64)
        g = torch.Generator().manual_seed(EVAL_SEED * 1_000_003 + int(i))
        T0 = perturb_pose(torch.as_tensor(T_gt), (1.0, 10.0), (0.002, 0.010), g).numpy()
        yield fr, T_gt, T0


def perframe_components(
    model, frames, tool, n_frames: int = 64, zero_modalities=(), progress=False, hand=None
) -> dict:
    """Which part of one refinement iteration helps: the per-frame hypotheses (no occlusion) scored unrefined,
    refined once, refined with the predicted rotation inverted or applied in the object frame instead of the
    camera frame, and with the predicted translation only (the hypothesis rotation kept).

    A rotation head that learned nothing makes "refined" worse in angle than "hypothesis" and no convention
    better; a convention bug shows as "rotation_inverted" or "rotation_object_frame" beating "refined".
    """
    from tqdm import tqdm

    keys = ("hypothesis", "refined", "rotation_inverted", "rotation_object_frame", "translation_only")
    touch = touch_reader(model.uses_haptics and model.cfg.touch, tool, hand)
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
            fr["rgb"],
            fr["depth"],
            fr["K"],
            T0,
            haptics,
            tool,
            iterations=1,
            zero_modalities=zero_modalities,
            touch=touch(fr),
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
    hand=None,
) -> dict:
    """Per-frame refinement errors per occlusion ratio on up to `n_frames` frames of a FrameDataset.

    Frame i's hypothesis comes from a generator seeded by (EVAL_SEED, i): the same at every ratio and for
    every model. Each frame is read once for all ratios. The entry "hypothesis" scores the unrefined
    hypotheses: the bar a refiner has to beat. `hand`: the episodes' HandSpec, needed by a model with touch
    channels (its fingertips against the hypothesis).
    """
    from tqdm import tqdm

    step = _step_fn(model, tool, zero_modalities, bf16, hand)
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


def _tracker_step(tracker, init: str, fps: float = 30.0):
    """(step, results) for `track_sequence`: each call is one `tracker.update` (started on the first call at
    the hypothesis `track_sequence` gives, the true pose, or with `reset(None)` for init "register");
    `results` collects every TrackResult."""
    from kinefuse.track.step import haptic_record

    results: list = []

    def step(frame: dict, T_hyp: np.ndarray) -> np.ndarray:
        if not results:
            tracker.reset(T_hyp if init == "truth" else None)
        t = len(results)
        res = tracker.update(frame["rgb"], frame["depth"], haptic_record(frame["haptics"]), t / fps)
        results.append(res)
        return res.T_cam_obj

    return step, results


def track_episode(
    model,
    frames: list[dict],
    tool,
    T_cam_palm: np.ndarray | None = None,
    init: str = "truth",
    recovery: bool = False,
    calibration=None,
    zero_modalities=(),
    bf16: bool = False,
    hand=None,
    iterations: int | None = None,
    hand_motion: bool = False,
    runtime: str = "torch",
    contact_step: bool = False,
) -> tuple[SequenceResult, list]:
    """Track one episode's frames with a `kinefuse.Tracker` (the exact, unfolded network): (errors, the
    TrackResult of every frame).

    Args:
        init: "truth" starts at the first frame's true pose (the paper's protocol), "register" with
            `reset(None)` (needs T_cam_palm).
        recovery: re-register after a "lost" update (False: open loop, the paper's protocol).
        calibration: the `Calibration` (or run folder) of the score and status.
        hand_motion: start each update from the estimate carried by the fingertips' motion
            (`TrackerConfig(hand_motion=True)`; False: from the last estimate, the paper's protocol).
        contact_step: lean on the touching fingertips where vision is blind
            (`TrackerConfig(contact_step=True)`).
        hand: the HandSpec of the episode (its fingertips give the registration's priors and the status's
            hand bound); the caller takes it from where it is recorded (`sequential`: the dataset's).
        iterations: refinement passes per update; None = the Tracker's default (the calibration's, else the
            paper's 2; 1 reaches camera rate, docs/tracking.md).
        runtime: what runs the network (`TrackerConfig(runtime=...)`): "torch" (default: the exact PyTorch
            copy that every documented figure comes from) or "onnx" (ONNX Runtime, the tracker's default on
            the CPU: the same network to float32 rounding, shorter evaluations).
    """
    from kinefuse.track.config import TrackerConfig
    from kinefuse.track.tracker import Tracker

    if hand is None:
        raise InputError(
            "track_episode: hand is required (the episode's HandSpec, e.g. data.io.episode_hand)"
        )

    if init not in INITS:
        raise InputError(f"--init {init!r}: expected one of {', '.join(INITS)}")
    if init == "register" and T_cam_palm is None:
        raise InputError("--init register: the episode has no T_cam_palm (the hand-eye transform)")
    tracker = Tracker(
        model,
        tool,
        hand,
        K=frames[0]["K"],
        T_cam_palm=T_cam_palm,
        calibration=calibration,
        config=TrackerConfig(
            iterations=iterations,
            bf16=bf16,
            recovery=recovery,
            hand_motion=hand_motion,
            contact_step=contact_step,
            zero_modalities=zero_modalities,
            fold_batchnorm=False,
            runtime=runtime,
        ),
    )
    step, results = _tracker_step(tracker, init)
    seq = track_sequence(step, frames, tool.model_points, tool.symmetry, tool.axis)
    return seq, results


def _loss_summary(seqs: list[SequenceResult], logs: list[list], tool, init: str) -> dict:
    """The Tracker's status against true divergence, what the status promises (`status_figures`),
    registration and recovery figures of one ratio."""
    per_episode = [diverged_updates(r.pos_cm, r.axis_deg) for r in seqs]
    diverged = np.concatenate(per_episode)
    status = np.array([o.status for log in logs for o in log])
    lost = status == "lost"
    blind = np.array([o.score <= 0.0 for log in logs for o in log])
    tp = int(np.sum(lost & diverged))
    # losses as events: a run of consecutive diverged frames of one episode, caught where "lost" is reported
    # on any of its frames (the per-frame figures weigh one long blind stretch as much as many short losses)
    events = [
        any(o.status == "lost" for o in log[a:b])
        for d, log in zip(per_episode, logs, strict=True)
        for a, b in true_runs(d)
    ]
    out = {
        "diverged_frames": int(diverged.sum()),
        "lost_frames": int(lost.sum()),
        # where the diverged frames are: what the tracker reported for them, and how many had no visual
        # evidence at all (score 0, e.g. the tool hidden): no status rule can tell those from good ones
        "diverged_by_status": {s: int(np.sum(diverged & (status == s))) for s in ("ok", "uncertain", "lost")},
        "diverged_no_evidence": int(np.sum(diverged & blind)),
        "diverged_frames_share": float(diverged.mean()),
        # beyond the task tolerance (the calibration's "lost": 2 cm or 20 deg of long axis)
        "off_tolerance_share": float(
            np.mean(np.concatenate([~within_tolerance(r.pos_cm, r.axis_deg) for r in seqs]))
        ),
        "diverged_share_axis": float(np.mean([d.any() for d in per_episode])),
        "lost_precision": tp / int(lost.sum()) if lost.any() else None,
        "lost_recall": tp / int(diverged.sum()) if diverged.any() else None,
        "diverged_events": len(events),
        "diverged_events_flagged": int(sum(events)),
        "status_share": {s: float(np.mean(status == s)) for s in ("ok", "uncertain", "lost")},
        **status_figures(
            [r.pos_cm for r in seqs],
            [r.axis_deg for r in seqs],
            [[o.status for o in log] for log in logs],
            [[o.note for o in log] for log in logs],
        ),
        "score_mean": float(np.mean([o.score for log in logs for o in log])),
        "recovered": int(sum(o.note == "recovered" for log in logs for o in log)),
        "recovery_failed": int(sum("recovery failed" in o.note for log in logs for o in log)),
        "kept_previous": int(sum("kept the previous pose" in o.note for log in logs for o in log)),
        "register_success": None,
        "register_adds_cm": None,
        "register_ms": None,
    }
    reg_ms = [o.timings_ms["register"] for log in logs for o in log if "register" in o.timings_ms]
    out["registrations"] = len(reg_ms)
    out["registration_ms_mean"] = float(np.mean(reg_ms)) if reg_ms else None
    if init == "register":
        first = np.array([r.adds_cm[0] for r in seqs])
        out["register_success"] = float(np.mean(first <= REGISTER_ADDS_SHARE * tool.diameter * 100.0))
        out["register_adds_cm"] = first.round(3).tolist()
        out["register_ms"] = float(np.mean([log[0].timings_ms["register"] for log in logs]))
    return out


def sequential(
    model,
    episodes: list[dict],
    tool,
    ratios=DEFAULT_OCCLUSION,
    zero_modalities=(),
    bf16: bool = False,
    progress: bool = False,
    max_frames: int | None = None,
    init: str = "truth",
    recovery: bool = False,
    calibration=None,
    hand=None,
    iterations: int | None = None,
    hand_motion: bool = False,
    runtime: str = "torch",
    contact_step: bool = False,
) -> dict:
    """Tracking of every episode per occlusion ratio with `kinefuse.Tracker` (`track_episode`); errors
    averaged over frames and episodes. The defaults are the paper's protocol: open loop from the true first
    pose.

    Args:
        episodes: manifest records (dicts with `path`) of the held-out episodes.
        max_frames: track only the first frames of each episode (tests).
        init: "truth" (the true first pose) or "register" (`Tracker.reset(None)`: registered from frame 0).
        recovery: re-register after a "lost" update.
        calibration: the score's `Calibration` or the run folder holding its tracking.json; None = the
            default calibration (the status figures are then uncalibrated; the poses of the default protocol
            do not depend on it).
        hand: the HandSpec of the episodes (e.g. `run_hand`'s); None = the one their dataset records
            (`kinefuse.data.io.episodes_hand`).
        iterations: refinement passes per tracker update; None = the calibration's (the passes its thresholds
            were fitted for: 1 for the shipped checkpoints), else the paper's 2.
        hand_motion: carry the estimate with the fingertips' motion between updates (`Tracker`).
        contact_step: lean on the touching fingertips where vision is blind (`Tracker`).
        runtime: what runs the network, "torch" (default) or "onnx" (`track_episode`).

    Returns:
        {ratio: {iterations, pos_cm, ang_deg, axis_deg, roll_deg, add_cm, adds_cm, adds_auc, n, diverged_share
        (episodes whose position passed 5 cm or geodesic angle 45 deg), diverged_at (list, None = never),
        diverged_share_axis (the same with the long-axis angle), diverged_frames_share (frames with position
        > 5 cm or long-axis angle > 45 deg), off_tolerance_share (frames beyond 2 cm or 20 deg of long axis,
        the task tolerance), diverged_frames and lost_frames (counts), diverged_by_status
        (diverged frames per reported status), diverged_no_evidence (diverged frames scored 0),
        lost_precision, lost_recall (status "lost" against those frames; None without any), diverged_events
        (runs of consecutive diverged frames within an episode) and diverged_events_flagged (those with
        "lost" on at least one of their frames), status_share, what the status promises
        (`kinefuse.eval.sequential.status_figures`: ok_precision, ok_updates, diverged_not_ok, events_caught,
        loss_events, loss_events_caught, loss_events_from_recovery, false_lost, tolerance_updates;
        computed whatever the flags), score_mean, runtime, recovered, recovery_failed, kept_previous
        (refinements refused by the keep-previous rule or the jump guard), registrations,
        registration_ms_mean (every registration, first and recoveries), register_success (init "register":
        share of episodes whose first pose is within 10 % of the tool's diameter in ADD-S; else None),
        register_adds_cm, register_ms (the first registrations), curve_pos_cm, curve_ang_deg, curve_axis_deg
        (mean error per step), and the hidden windows of the tracked frames (runs of >= 30 frames with the
        data's visible_fraction < 0.25, whatever the synthetic occlusion; `window_summary`): windows,
        window_episodes, window_end_cm and window_end_axis_deg (error at each window's last frame, mean over
        windows), window_pos_cm and window_axis_deg (mean over the frames inside windows), reacquire_frames
        (mean frames after a window until position <= 1 cm and long axis <= 10 deg hold for 5 frames, over the
        re-acquired windows), reacquire_frames_max, windows_reacquired, windows_not_reacquired (not before the
        next window or the episode's end), windows_open_at_end, window_list (per window); the means are None
        without windows}}.
    """
    from kinefuse.data.io import episodes_hand

    if init not in INITS:
        raise InputError(f"--init {init!r}: expected one of {', '.join(INITS)}")
    if hand is None:
        hand = episodes_hand(episodes)
    calibration, iterations = _calibration_and_iterations(calibration, iterations)
    options = dict(
        init=init,
        recovery=recovery,
        hand_motion=hand_motion,
        contact_step=contact_step,
        calibration=calibration,
        zero_modalities=zero_modalities,
        bf16=bf16,
        iterations=iterations,
        runtime=runtime,
    )
    per_ratio, windows = _track_episodes(model, episodes, tool, hand, ratios, max_frames, progress, options)
    return {
        f"{ratio:.1f}": _ratio_summary(pairs, windows, tool, init, iterations, calibration, runtime)
        for ratio, pairs in per_ratio.items()
    }


def _calibration_and_iterations(calibration, iterations: int | None):
    """The score's `Calibration` (one given, or loaded from a run folder / the default, quietly: the source is
    reported in the results) and the refinement passes per update (the calibration's, else the paper's)."""
    import warnings

    from kinefuse.track.confidence import Calibration, CalibrationWarning, load_calibration

    if not isinstance(calibration, Calibration):
        with warnings.catch_warnings():  # the source is reported in the results' "calibration"
            warnings.simplefilter("ignore", CalibrationWarning)
            calibration = load_calibration(calibration)
    if iterations is None:
        from kinefuse.track.tracker import PAPER_ITERATIONS

        iterations = calibration.iterations or PAPER_ITERATIONS
    return calibration, iterations


def _track_episodes(
    model, episodes: list[dict], tool, hand, ratios, max_frames: int | None, progress: bool, options: dict
) -> tuple[dict[float, list], list[list[tuple[int, int]]]]:
    """Track every episode (its first `max_frames`) at every occlusion ratio (`_track` with `options`).

    Returns {ratio: [(SequenceResult, log) per episode]} and the hidden windows of each episode's tracked
    frames.
    """
    from itertools import islice

    from tqdm import tqdm

    from kinefuse.data.io import EpisodeReader

    per_ratio: dict[float, list] = {r: [] for r in ratios}
    windows: list[list[tuple[int, int]]] = []  # the hidden windows of each episode's tracked frames
    for k, ep in enumerate(tqdm(episodes, desc="sequential", disable=not progress, leave=False)):
        frames = list(islice(episode_frames(Path(ep["path"])), max_frames))  # decoded once for every ratio
        with EpisodeReader(Path(ep["path"])) as r:
            T_cam_palm = r.T_cam_palm
            windows.append(hidden_windows(r.lowdim()[S.VISIBLE_FRACTION][: len(frames)]))
        for ratio in ratios:
            occluded = list(occluded_frames(frames, ratio, EVAL_SEED, k))
            per_ratio[ratio].append(_track(model, occluded, tool, hand, T_cam_palm=T_cam_palm, **options))
    return per_ratio, windows


def _ratio_summary(
    pairs: list, windows: list, tool, init: str, iterations: int, calibration, runtime: str
) -> dict:
    """The results of one occlusion ratio (`sequential`'s Returns) from its (SequenceResult, log) pairs."""
    results = [p[0] for p in pairs]
    T = min(len(r.pos_cm) for r in results)
    errors = (
        np.concatenate([getattr(r, a) for r in results])
        for a in ("pos_cm", "ang_deg", "add_cm", "adds_cm", "axis_deg", "roll_deg")
    )
    summary = {"iterations": iterations, **_summary(*errors)}
    diverged = [r.diverged_at for r in results]
    summary.update(
        diverged_share=float(np.mean([d is not None for d in diverged])),
        diverged_at=diverged,
        **_loss_summary(results, [p[1] for p in pairs], tool, init),
        calibration=calibration.source,
        runtime=runtime,
        curve_pos_cm=np.mean([r.pos_cm[:T] for r in results], axis=0).round(4).tolist(),
        curve_ang_deg=np.mean([r.ang_deg[:T] for r in results], axis=0).round(3).tolist(),
        curve_axis_deg=np.mean([r.axis_deg[:T] for r in results], axis=0).round(3).tolist(),
        **window_summary([window_errors(r, w) for r, w in zip(results, windows, strict=True)]),
    )
    return summary


def _track(model, frames, tool, hand, **options):
    """`track_episode` (a seam for tests: the hand, then the options as keywords)."""
    return track_episode(model, frames, tool, hand=hand, **options)


def run_hand(model, config: dict, data, run: str = "run", flag: str = "--data"):
    """The hand to evaluate a run on a dataset with: the dataset's (`kinefuse.data.io.dataset_hand`, the hand
    its haptics belong to), refused when the run's model reads haptics and was trained on another hand (its
    config.json's "hand"; our hand for checkpoints without a signature).

    Raises:
        InputError: one line naming the run, the dataset and the difference.
    """
    from kinefuse.data.io import dataset_hand
    from kinefuse.hand import hand_signature, record_signature, signature_difference

    hand = dataset_hand(data)
    if model.uses_haptics:
        diff = signature_difference(record_signature(config.get("hand")), hand_signature(hand))
        if diff is not None:
            raise InputError(f"{flag} {data}: its episodes are of another hand than run {run}'s: {diff}")
    return hand
