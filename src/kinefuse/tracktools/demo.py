"""`kinefuse demo` and `kinefuse track`: track an episode; write a table, a video, a plot, a Rerun recording.

The demo simulates a new episode of the hard benchmark (`kinefuse generate --preset hard`: the fingers alone
hold and turn the tool, and a moving occluder hides it for 1-2 s, 1-2 times; plus seeded synthetic
occlusion of `--occlusion` of the tool's region), tracks it with the shipped V-only and KineFuse checkpoints
from the true first pose, and writes into OUT: `tracking.mp4` (side by side; `tracking.png` is one frame of
it), `errors.png`, `tracking.rrd` and `summary.json`.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from kinefuse.fileio import atomic_write_json
from kinefuse.track.pretrained import pretrained
from kinefuse.track.tracker import Tracker
from kinefuse.tracktools.offline import (
    has_truth,
    mean_or_none,
    summary_table,
    track_frames,
    write_error_plot,
    write_rerun,
    write_video,
)

DEMO_CHECKPOINTS = {
    "vonly": "vonly-held-cpu",
    "kinefuse": "kinefuse-held-cpu",
}  # trained on the hard benchmark
# The episode of the demo: the hard benchmark's (config.DATA_PRESETS["hard"]): held motion, hidden windows.
DEMO_MOTION = "held"
DEMO_OCCLUDERS = "windows"


def frames_of(arrays: dict) -> list[dict]:
    """Per-frame dicts (rgb, depth, mask, K, T_cam_obj, haptics) from episode arrays in the schema."""
    from kinefuse.data.haptics import haptic_tensors

    haptics = haptic_tensors(arrays)
    return [
        {
            "rgb": arrays["rgb"][t],
            "depth": arrays["depth"][t],
            "mask": arrays["mask"][t],
            "K": arrays["K"],
            "T_cam_obj": arrays["T_cam_obj"][t],
            "haptics": haptics[t],
        }
        for t in range(len(arrays["rgb"]))
    ]


def ok_figures(r: dict) -> dict:
    """The status share of one model's track (`track_frames`' entry): ok_share, the share of updates reported
    "ok", and ok_precision, the share of those within the task tolerance (position <= LOST_POS_CM and
    long-axis angle <= LOST_AXIS_DEG: `kinefuse.eval.sequential.status_figures`' definition); None without
    an "ok" update or without ground truth."""
    from kinefuse.track.confidence import within_tolerance

    status = np.asarray(r["status"], dtype=object)
    ok = status == "ok"
    pos, axis = np.asarray(r["pos_cm"], dtype=np.float64), np.asarray(r["axis_deg"], dtype=np.float64)
    truth = bool(len(pos)) and bool(np.all(np.isfinite(pos)) and np.all(np.isfinite(axis)))
    within = within_tolerance(pos, axis)
    return {
        "ok_share": float(ok.mean()) if ok.size else None,
        "ok_precision": float(np.mean(within[ok])) if truth and ok.any() else None,
    }


def ok_table(models: dict) -> str:
    """The status lines of the summary: per model, the share of "ok" updates and their precision."""
    from kinefuse.track.confidence import LOST_AXIS_DEG, LOST_POS_CM

    def pct(x: float | None) -> str:
        return "n/a" if x is None else f"{x:.0%}"

    lines = [
        f"{'model':<12} {'ok share':>8} {f'ok within {LOST_POS_CM:g} cm, {LOST_AXIS_DEG:g} deg axis':>26}"
    ]
    lines += [
        f"{name:<12} {pct(m['ok_share']):>8} {pct(m['ok_precision']):>26}" for name, m in models.items()
    ]
    return "\n".join(lines)


def track_and_report(
    checkpoints: dict[str, str],
    frames: list[dict],
    T_cam_palm: np.ndarray,
    out: Path,
    title: str,
    log=print,
    T_init: np.ndarray | None = None,
    jump_mm: float | None = None,
    tag_plate=None,
    tool=None,
    hand=None,
) -> dict:
    """Track `frames` with each checkpoint and write every output; returns the summary.

    `tool`: the Tool to track (default: each checkpoint's own, from its config.json). `hand`: the HandSpec of
    the frames' haptics (default: each checkpoint's own, from its config.json; a checkpoint that reads
    haptics refuses another hand, `Tracker.from_run`); the Rerun recording draws the first tracker's.

    With `tag_plate` (a `kinefuse.tracktools.apriltag.TagPlate`), the summary also has "apriltag": each
    model's error against the tag's reference pose where the tag is seen (and the tag's error against the
    truth), and its table is appended to the summary's table.

    `T_init` starts the tracks (default: frame 0's true pose). Every model's summary has the proxy metrics
    (`kinefuse.tracktools.proxy`: jitter, failures with jumps over `jump_mm`, status counts) and the share of
    "ok" updates and their precision (`ok_figures`, also a second table below the errors); the error means and
    the precision are None for frames without ground truth.
    """
    from kinefuse.tracktools.proxy import FAILURE_JUMP_MM, proxy_metrics

    jump_mm = FAILURE_JUMP_MM if jump_mm is None else float(jump_mm)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    K = frames[0]["K"]
    hw = frames[0]["rgb"].shape[:2]
    # with the hand-eye transform: the hand's checks of the status and the fingertip priors of recovery
    kw = {"K": K, "image_hw": hw, "tool": tool, "hand": hand, "T_cam_palm": T_cam_palm}
    trackers = {name: Tracker.from_run(pretrained(ckpt), **kw) for name, ckpt in checkpoints.items()}
    t0 = time.perf_counter()
    results = track_frames(trackers, frames, T_init=T_init)
    t_track = time.perf_counter() - t0
    table = summary_table(results, jump_mm)
    first = next(iter(trackers.values()))
    tool = first.tool
    files = {
        "video": write_video(results, frames, tool, out / "tracking.mp4"),
        "errors_plot": write_error_plot(results, out / "errors.png", title),
        "rerun": write_rerun(results, frames, first.hand, T_cam_palm, out / "tracking.rrd"),
    }
    summary = {
        "title": title,
        "frames": len(frames),
        "ground_truth": has_truth(frames),
        "track_wall_s": round(t_track, 2),
        "models": {
            name: {
                "checkpoint": str(checkpoints[name]),
                "pos_cm_mean": mean_or_none(r["pos_cm"]),
                "ang_deg_mean": mean_or_none(r["ang_deg"]),
                "axis_deg_mean": mean_or_none(r["axis_deg"]),
                "roll_deg_mean": mean_or_none(r["roll_deg"]),
                "update_ms_median": float(np.median(r["ms"])),
                "hz": float(1000.0 / np.median(r["ms"])),
                "kept_previous": int(sum("kept" in n for n in r.get("note", ()))),
                "score_mean": float(np.mean(r["score"])) if "score" in r else None,
                "iterations": trackers[name].iterations,
                "hand_checks": trackers[name].T_cam_palm is not None,  # the status's hand and contact rules
                "recovered": int(sum("recovered" in n for n in r.get("note", ()))),
                **proxy_metrics(r["T"], r["status"], jump_mm),
                **ok_figures(r),
            }
            for name, r in results.items()
        },
        "files": {k: str(v) for k, v in files.items()},
    }
    table = f"{table}\n\n{ok_table(summary['models'])}"
    summary["table"] = table
    if tag_plate is not None:
        from kinefuse.tracktools.apriltag import tag_report

        summary["apriltag"] = tag_report(results, frames, tag_plate, tool)
        summary["table"] = f"{table}\n\n{summary['apriltag']['table']}"
    atomic_write_json(out / "summary.json", summary)
    return summary


def checkpoints_tool(checkpoints: dict[str, str], tool_spec: str | None = None):
    """The tool record to simulate and track: `tool_spec`'s (a built-in name, variant:N or a mesh file) when
    given, else the tool the checkpoints of one tool were trained on (a bare built-in name for older
    config.json files). A checkpoint trained on several tools takes any tool.

    Raises:
        InputError: a one-tool checkpoint was trained on another tool than `tool_spec` or than another
            checkpoint, or every checkpoint was trained on several tools and no `tool_spec` names one.
    """
    from kinefuse.errors import InputError
    from kinefuse.models.checkpoint import load_config
    from kinefuse.objects import config_tool_records, spec_record, tool_difference

    fixed = {}  # the checkpoints of one tool: name -> its record
    for name, ckpt in checkpoints.items():
        records = config_tool_records(load_config(ckpt))
        if len(records) == 1:
            fixed[name] = records[0]
    if tool_spec is not None:
        record = spec_record(tool_spec)
        for name, rec in fixed.items():
            diff = tool_difference(rec, record, f"--{name} was trained on")
            if diff is not None:
                raise InputError(
                    f"--tool {tool_spec}: {diff}; the demo tracks with checkpoints of the tool it simulates: "
                    "generate and train runs on this tool and pass them as --vonly RUN --kinefuse RUN "
                    "(docs/objects.md, 'Bring your own tool')"
                )
        return record
    if not fixed:
        raise InputError("--tool: every checkpoint was trained on several tools; name the tool to simulate")
    first, record = next(iter(fixed.items()))
    for name, rec in fixed.items():
        diff = tool_difference(record, rec, f"--{first} was trained on")
        if diff is not None:
            raise InputError(f"--{name} {checkpoints[name]}: {diff}; the demo simulates one tool")
    return record


def checkpoints_hand(checkpoints: dict[str, str]) -> dict:
    """The EpisodeConfig keywords (hand_urdf, hand_sensing, hand_palm, package_path) of the hand the
    checkpoints were trained on (their config.json's "hand", checked by `kinefuse.hand.hand_from_record`);
    empty for our hand.

    Raises:
        InputError: two checkpoints were trained on different hands, or a recorded hand changed.
    """
    from kinefuse.errors import InputError
    from kinefuse.hand import hand_from_record, record_signature, signature_difference
    from kinefuse.models.checkpoint import load_config

    first, sig, kw = None, None, {}
    for name, ckpt in checkpoints.items():
        rec = load_config(ckpt).get("hand")
        if sig is None:
            hand_from_record(rec, f"{ckpt}/config.json")  # the URDF is still there and still the same
            src = rec.get("source") if isinstance(rec, dict) else None
            if isinstance(src, dict) and not src.get("default"):
                kw = {
                    "hand_urdf": src["urdf"],
                    "hand_sensing": src.get("sensing"),
                    "hand_palm": src.get("palm"),
                    "package_path": tuple(src.get("package_path") or ()),
                }
            first, sig = name, record_signature(rec)
            continue
        diff = signature_difference(sig, record_signature(rec))
        if diff is not None:
            raise InputError(f"--{name} {ckpt}: {diff} (--{first}'s); the demo simulates one hand")
    return kw


def run_demo(
    out: str | Path = "out/demo-track",
    occlusion: float = 0.3,
    seed: int = 0,
    frames: int = 200,
    width: int = 640,
    height: int = 480,
    checkpoints: dict[str, str] | None = None,
    log=print,
    tool_spec: str | None = None,
) -> dict:
    """Simulate a new occluded episode, track it with V-only and KineFuse, write the outputs into `out`.
    The tool is the checkpoints' (`checkpoints_tool`), or `tool_spec` (needed when both checkpoints were
    trained on several tools)."""
    from kinefuse.data.augment import occluded_frames
    from kinefuse.errors import InputError
    from kinefuse.objects import tool_from_record, tool_spec_of
    from kinefuse.sim import EpisodeConfig, simulate_episode

    if not 0.0 <= occlusion < 1.0:
        raise InputError(f"--occlusion {occlusion}: must be in [0, 1)")
    checkpoints = {k: str(pretrained(v)) for k, v in (checkpoints or DEMO_CHECKPOINTS).items()}  # fail early
    record = checkpoints_tool(checkpoints, tool_spec)
    spec, scale, symmetry = tool_spec_of(record)
    hand_kw = checkpoints_hand(checkpoints)
    t0 = time.perf_counter()
    arrays, attrs = simulate_episode(
        EpisodeConfig(
            tool=spec,
            frames=frames,
            occluders=DEMO_OCCLUDERS,
            motion=DEMO_MOTION,
            width=width,
            height=height,
            tool_scale=scale,
            tool_symmetry=symmetry,
            **hand_kw,
        ),
        seed,
    )
    t_sim = time.perf_counter() - t0
    log(
        f"simulated {len(arrays['rgb'])} frames ({attrs['object_name']}, {DEMO_MOTION} motion, hidden "
        f"windows, seed {seed}) in {t_sim:.1f} s; synthetic occlusion {occlusion:.0%}"
    )
    fr = list(occluded_frames(frames_of(arrays), occlusion, seed, 0))
    title = f"hidden windows + {occlusion:.0%} synthetic occlusion, seed {seed}"
    tool = tool_from_record(record, "the demo's tool")  # named: a checkpoint of several tools needs it
    summary = track_and_report(checkpoints, fr, arrays["T_cam_palm"], Path(out), title, log, tool=tool)
    summary.update(
        simulate_wall_s=round(t_sim, 2),
        occlusion=occlusion,
        seed=seed,
        total_wall_s=round(time.perf_counter() - t0, 2),
    )
    atomic_write_json(Path(out) / "summary.json", summary)
    return summary


def check_jump_mm(jump_mm) -> None:
    """`--jump-mm`: None (the default, FAILURE_JUMP_MM) or a finite number of millimetres > 0."""
    from kinefuse.errors import InputError

    if jump_mm is not None and not (np.isfinite(jump_mm) and jump_mm > 0):
        raise InputError(f"--jump-mm {jump_mm}: must be a finite number of millimetres > 0")


def run_track(
    episode: str | Path,
    checkpoint: str,
    out: str | Path,
    log=print,
    topics: str | Path | None = None,
    jump_mm: float | None = None,
    tag: str | Path | None = None,
    new_tool: bool = False,
    tool_spec: str | None = None,
) -> dict:
    """Track a recorded episode with one checkpoint: an HDF5 file in the documented schema, or a ROS 2
    recording (an .mcap file or a rosbag2 folder, topics per `topics`; `kinefuse.data.ros`), read as a
    `kinefuse.track.source` file source. `tag`: an AprilTag plate file (`kinefuse.tracktools.apriltag`) for
    tag-based errors.

    The tool is the checkpoint's (its config.json). An HDF5 episode of another tool (`episode_tool_record`:
    its dataset manifest's record) is refused unless `new_tool`, which tracks it with the episode's own tool
    (a model on a tool it was not trained on); a recording carries no tool and is tracked with the run's, or
    with `tool_spec` (a built-in name, variant:N or a mesh file; `recording_tool`), which a run trained on
    several tools needs.
    The hand is the episode's (`kinefuse.data.io.episode_hand`: its dataset's record or its sim config),
    refused by a checkpoint that reads haptics and was trained on another; a recording's joints are read
    as the checkpoint's hand names them."""
    from kinefuse.track.source import RecordingSource, frames_of_source, open_source
    from kinefuse.tracktools.apriltag import load_plate

    check_jump_mm(jump_mm)
    plate = None if tag is None else load_plate(tag)
    name = Path(str(checkpoint)).name
    from kinefuse.data import ros
    from kinefuse.data.io import episode_hand

    if ros.is_recording(episode):
        from kinefuse.hand import hand_from_record
        from kinefuse.models.checkpoint import load_config

        run_dir = pretrained(str(checkpoint))
        hand = hand_from_record(load_config(run_dir).get("hand"), f"{run_dir}/config.json")
        source = open_source(episode, topics, hand=hand)
    else:
        source = open_source(episode, topics)
        hand = episode_hand(episode, source.attrs)
    recording = isinstance(source, RecordingSource)
    if recording:
        tool = recording_tool(checkpoint, tool_spec, new_tool)
    elif tool_spec is not None:
        from kinefuse.errors import InputError

        raise InputError(f"--tool {tool_spec}: {episode} records its own tool; --tool is for ROS recordings")
    else:
        tool = episode_tool_for(episode, source.attrs, checkpoint, new_tool)
    if recording:
        info = source.info
        log(
            f"{episode}: {info['frames']} frames at {info['fps']:.1f} Hz, depth {info['depth_encoding']}, "
            f"ground truth {'yes' if info['ground_truth'] else 'no'}"
        )
    summary = track_and_report(
        {name: checkpoint},
        frames_of_source(source),
        source.T_cam_palm,
        Path(out),
        Path(episode).name,
        log,
        T_init=source.T_init,
        jump_mm=jump_mm,
        tag_plate=plate,
        tool=tool,
        hand=hand,
    )
    if recording:
        summary["recording"] = source.info
        atomic_write_json(Path(out) / "summary.json", summary)
    return summary


def recording_tool(checkpoint, tool_spec: str | None, new_tool: bool):
    """The tool to track a ROS recording with (it carries none): None (the checkpoint's own) without
    `tool_spec`; the named tool for a checkpoint trained on several tools, or with `new_tool`; else an
    InputError naming the difference. A family checkpoint without `tool_spec` is an InputError listing its
    tools."""
    from kinefuse.errors import InputError
    from kinefuse.models.checkpoint import load_config
    from kinefuse.objects import config_tool_names, is_tool_family, spec_record, tool_from_record, unseen_tool

    config = load_config(pretrained(str(checkpoint)))
    family = is_tool_family(config)
    if tool_spec is None:
        if family:
            names = ", ".join(config_tool_names(config))
            raise InputError(
                f"--tool: {checkpoint} was trained on several tools ({names}); name the recording's tool "
                "with --tool NAME|MESH"
            )
        return None
    record = spec_record(tool_spec)
    diff = None if family else unseen_tool(config, record)
    if diff is not None and not new_tool:
        raise InputError(f"--tool {tool_spec}: {diff}; pass --new-tool to track it with this tool")
    return tool_from_record(record, f"--tool {tool_spec}")


def episode_tool_for(episode, attrs: dict, checkpoint, new_tool: bool):
    """The tool to track an HDF5 episode with: None (the checkpoint's own) when the episode shows it, the
    episode's tool with `new_tool` or for a checkpoint trained on several tools (any tool, seen or not),
    else an InputError naming the difference."""
    from kinefuse.data.io import episode_tool_record
    from kinefuse.errors import InputError
    from kinefuse.models.checkpoint import load_config
    from kinefuse.objects import is_tool_family, tool_from_record, unseen_tool

    record = episode_tool_record(episode, attrs)
    config = load_config(pretrained(str(checkpoint)))
    if is_tool_family(config):
        return tool_from_record(record, str(episode))
    diff = unseen_tool(config, record)
    if diff is None:
        return None
    if not new_tool:
        raise InputError(f"--episode {episode}: {diff}; pass --new-tool to track it with the episode's tool")
    return tool_from_record(record, str(episode))
