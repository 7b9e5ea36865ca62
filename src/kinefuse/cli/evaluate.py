"""`kinefuse evaluate --run RUN --data DIR --mode perframe|sequential [--occlusion 0,0.1,...] [--json]`.

Scores one trained model on the held-out split: per-frame refinement from perturbed hypotheses, or sequential
tracking with `kinefuse.Tracker`, at each synthetic occlusion ratio (the same masks and hypotheses for every
model). The table gives per ratio the position error, the long axis's angle (what matters for a slender tool),
the roll about it (hard to see on a thin tool) and the geodesic angle (both together), in `kinefuse demo`'s
words, then ADD, ADD-S and its AUC. Sequential tracking is by default the paper's protocol, open loop from the
true first pose; `--init register` starts from the pose registered from the first frame, `--recovery`
re-registers after a "lost" update and `--hand-motion` starts each update from the estimate carried by the
fingertips (the three together: the Tracker as shipped). Its table adds the loss-of-track figures: status
"lost" against true divergence (position > 5 cm or long-axis angle > 45 deg) per frame, and with `--init
register` the share of episodes registered within 10 % of the tool's diameter (ADD-S) and the time per
registration (docs/tracking.md). Below it, what the status promises a controller acting on it: the share of
"ok" updates and of those within 2 cm and 20 deg of long axis, of the diverged updates not "ok", of the losses
(>= 10 diverged updates in a row) caught within 15 updates, and of the updates within tolerance reported
"lost" (docs/evaluation.md). Then, for the hidden windows of the data (>= 30 frames with visible fraction <
0.25, e.g. `kinefuse generate --preset hard`): the error at the end of the windows and inside them, and the
frames needed to re-acquire after each (docs/evaluation.md).

The tool is the dataset's (its manifest's record), and the output says which it is and whether the model saw
it in training. A run trained on a family of tools (a dataset of several, docs/training.md) evaluates on any
tool: the refiner renders the dataset's mesh, as FoundationPose does with a new mesh. A run of one tool
refuses a dataset of another, unless `--any-tool` (or its older name `--new-tool`) says to evaluate the model
on a tool it never saw. The hand is the dataset's (its manifest's record: the
Tracker's fingertip priors and hand bound); a model that reads haptics and was trained on another hand (its
config.json's signature) is refused.
"""

from __future__ import annotations

import argparse
import json
import sys


def _ratios(text: str) -> tuple[float, ...]:
    from kinefuse.errors import InputError

    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"--occlusion {text!r}: expected comma-separated ratios such as 0,0.3,0.9") from None
    if not vals or any(not 0.0 <= v < 1.0 for v in vals):
        raise InputError(f"--occlusion {text!r}: ratios must lie in [0, 1)")
    return vals


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.0%}"


def _num(x: float | None, width: int, digits: int) -> str:
    return f"{'n/a':>{width}}" if x is None else f"{x:>{width}.{digits}f}"


def window_table(res: dict) -> list[str]:
    """The hidden-window lines of a sequential evaluation's table (one row per occlusion ratio): error at the
    end of the windows and inside them, frames to re-acquire, windows re-acquired / not / open at the end."""
    from kinefuse.data.stats import HIDDEN_MIN_FRAMES, HIDDEN_VISIBLE_MAX
    from kinefuse.eval.sequential import REACQUIRE_AXIS_DEG, REACQUIRE_HOLD_FRAMES, REACQUIRE_POS_CM

    first = next(iter(res.values()))
    head = (
        f"hidden windows (>= {HIDDEN_MIN_FRAMES} frames with visible fraction < {HIDDEN_VISIBLE_MAX:g}): "
        f"{first['windows']} in {first['window_episodes']} episodes"
    )
    if not first["windows"]:
        return [head]
    lines = [
        head + f"; re-acquired: <= {REACQUIRE_POS_CM:g} cm and <= {REACQUIRE_AXIS_DEG:g} deg of long axis "
        f"on {REACQUIRE_HOLD_FRAMES} frames in a row",
        f"{'occl.':>6} {'end cm':>8} {'end axis':>8} {'in cm':>8} {'in axis':>8} {'reacq fr':>8} "
        f"{'max fr':>6} {'reacq.':>7} {'never':>5} {'open':>4}",
    ]
    for r, m in res.items():
        lines.append(
            f"{float(r):>6.0%} {_num(m['window_end_cm'], 8, 3)} {_num(m['window_end_axis_deg'], 8, 2)} "
            f"{_num(m['window_pos_cm'], 8, 3)} {_num(m['window_axis_deg'], 8, 2)} "
            f"{_num(m['reacquire_frames'], 8, 1)} "
            f"{m['reacquire_frames_max'] if m['reacquire_frames_max'] is not None else 'n/a':>6} "
            f"{m['windows_reacquired']:>3}/{m['windows']:<3} {m['windows_not_reacquired']:>5} "
            f"{m['windows_open_at_end']:>4}"
        )
    return lines


def status_table(res: dict) -> list[str]:
    """The lines of what the status promises (one row per occlusion ratio, a target row above):
    `kinefuse.eval.sequential.status_figures`' ok share and ok precision, diverged updates not "ok", loss
    events caught (caught / events; "by recov.": the events a re-registration started) and "lost" within
    tolerance."""
    from kinefuse.eval.sequential import (
        DIVERGE_ANG_DEG,
        DIVERGE_POS_CM,
        EVENT_CATCH_UPDATES,
        LOSS_EVENT_MIN_UPDATES,
        STATUS_TARGETS,
        TOLERANCE_AXIS_DEG,
        TOLERANCE_POS_CM,
    )

    def target(key: str) -> str:
        op, bound = STATUS_TARGETS[key]
        return f"{op} {bound:.0%}"

    lines = [
        f"status: ok within <= {TOLERANCE_POS_CM:g} cm and <= {TOLERANCE_AXIS_DEG:g} deg of long axis, "
        f"diverged > {DIVERGE_POS_CM:g} cm or > {DIVERGE_ANG_DEG:g} deg, losses of >= "
        f"{LOSS_EVENT_MIN_UPDATES} diverged updates caught by 'lost' or a successful re-registration within "
        f"{EVENT_CATCH_UPDATES} updates",
        f"{'occl.':>6} {'ok':>5} {'ok prec':>8} {'div not ok':>10} {'caught':>7} {'events':>7} "
        f"{'by recov.':>9} {'false lost':>10}",
        f"{'target':>6} {'':>5} {target('ok_precision'):>8} {target('diverged_not_ok'):>10} "
        f"{target('events_caught'):>7} {'':>7} {'':>9} {target('false_lost'):>10}",
    ]
    for r, m in res.items():
        lines.append(
            f"{float(r):>6.0%} {m['status_share']['ok']:>5.0%} {_pct(m['ok_precision']):>8} "
            f"{_pct(m['diverged_not_ok']):>10} {_pct(m['events_caught']):>7} "
            f"{m['loss_events_caught']:>3}/{m['loss_events']:<3} {m['loss_events_from_recovery']:>9} "
            f"{_pct(m['false_lost']):>10}"
        )
    return lines


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("evaluate", help="score one trained model on held-out data", description=__doc__)
    p.add_argument(
        "--run",
        required=True,
        help="run folder from `kinefuse train`, or a shipped checkpoint's name (vonly-cpu, kinefuse-cpu)",
    )
    p.add_argument("--data", required=True, help="dataset folder from `kinefuse generate`")
    p.add_argument(
        "--mode",
        required=True,
        choices=("perframe", "sequential", "components"),
        help="components: which part of one refinement helps (no occlusion; --frames frames)",
    )
    p.add_argument("--occlusion", default="0,0.1,0.3,0.5,0.7,0.9", help="synthetic occlusion ratios")
    p.add_argument("--split", default="test", choices=("train", "val", "test"), help="default: test")
    p.add_argument(
        "--frames",
        type=int,
        default=200,
        help="per-frame and components modes: frames scored, >= 1 (default 200)",
    )
    p.add_argument(
        "--zero-haptics", default="", help="modalities zeroed at inference: proprio, ft, contact, all"
    )
    p.add_argument(
        "--init",
        default="truth",
        choices=("truth", "register"),
        help="sequential mode: start from the true first pose (default, the paper's protocol) or register it "
        "from the first frame (Tracker.reset(None))",
    )
    p.add_argument(
        "--recovery",
        action="store_true",
        help="sequential mode: re-register after a 'lost' update (default off: open loop, as the paper)",
    )
    p.add_argument(
        "--hand-motion",
        action="store_true",
        help="sequential mode: start each update from the estimate carried by the fingertips' motion since "
        "the last frame (TrackerConfig(hand_motion=True); default off: from the last estimate, as the paper)",
    )
    p.add_argument(
        "--contact-step",
        action="store_true",
        help="sequential mode: where the crop sees little of the tool, hold the carried estimate against the "
        "refinement and put the touching fingertips on the tool's surface (TrackerConfig(contact_step=True))",
    )
    p.add_argument(
        "--iterations",
        type=int,
        default=None,
        help="sequential mode: refinement passes per tracker update (default: the checkpoint's "
        "calibration's, 1 for the shipped checkpoints, camera rate; else 2, the paper's)",
    )
    p.add_argument(
        "--runtime",
        default="torch",
        choices=("torch", "onnx"),
        help="sequential mode: what runs the network; torch (default: the exact PyTorch network every "
        "documented figure comes from) or onnx (ONNX Runtime, the tracker's default on the CPU: the same "
        "network to float32 rounding, shorter evaluations)",
    )
    p.add_argument(
        "--any-tool",
        "--new-tool",
        dest="new_tool",
        action="store_true",
        help="a run of one tool: evaluate on the dataset's tool even though the run was trained on another "
        "(default: refused; a run trained on several tools takes any tool without it)",
    )
    p.add_argument("--json", action="store_true", help="machine-readable results on stdout")
    return p


def data_tool(run_config: dict, data, split: str, new_tool: bool, flag: str = "--data"):
    """(tool, note): the tool of a dataset split, checked against the run's training tools; note is None when
    the model was trained on it, else the one line saying it was not (an unseen tool). A run trained on
    several tools accepts any tool; a run of one tool accepts another only with `new_tool` (--any-tool).

    Raises:
        InputError: the split holds several tools, or another tool than a one-tool run's without `new_tool`.
    """
    from kinefuse.data.dataset import FrameDataset
    from kinefuse.data.io import dataset_tool_record
    from kinefuse.errors import InputError
    from kinefuse.objects import is_tool_family, tool_from_record, unseen_tool

    names = sorted({e["object"] for e in FrameDataset(data, split=split, verify=False).episodes})
    if len(names) != 1:
        raise InputError(f"{flag} {data}: its {split} split holds {len(names)} tools ({', '.join(names)})")
    record = dataset_tool_record(data, names[0])
    diff = unseen_tool(run_config, record)
    if diff is not None and not new_tool and not is_tool_family(run_config):
        raise InputError(f"{flag} {data}: {diff}; pass --any-tool (--new-tool) to evaluate on it anyway")
    return tool_from_record(record, f"{data}/manifest.json"), diff


def _check_flags(args: argparse.Namespace) -> None:
    """Refuse the options that do not go with --mode, and bad numbers, before anything is loaded."""
    from kinefuse.errors import InputError

    seq_flags = {
        "--recovery": args.recovery,
        "--hand-motion": args.hand_motion,
        "--contact-step": args.contact_step,
        "--init": args.init != "truth",
    }
    if args.mode != "sequential" and any(seq_flags.values()):
        flag = next(f for f, on in seq_flags.items() if on)
        raise InputError(f"{flag}: only with --mode sequential")
    if args.mode != "sequential" and args.frames < 1:
        raise InputError(f"--frames {args.frames}: expected an integer >= 1 (frames scored)")
    if args.iterations is not None and args.iterations < 1:
        raise InputError(f"--iterations {args.iterations}: expected an integer >= 1")
    if args.mode != "sequential" and args.runtime != "torch":
        raise InputError("--runtime: only with --mode sequential (the per-frame modes run PyTorch)")
    if args.mode != "sequential" and args.iterations is not None:
        raise InputError("--iterations: only with --mode sequential (the per-frame modes use the paper's 2)")


def _evaluate(args, model, run_dir, frames, tool, hand, ratios, zero) -> dict:
    from kinefuse.eval.evaluate import perframe, perframe_components, sequential

    if args.mode == "perframe":
        return perframe(model, frames, tool, ratios, args.frames, zero, progress=True, hand=hand)
    if args.mode == "components":
        return perframe_components(model, frames, tool, args.frames, zero, progress=True, hand=hand)
    return sequential(
        model,
        frames.episodes,
        tool,
        ratios,
        zero,
        progress=True,
        init=args.init,
        recovery=args.recovery,
        hand_motion=args.hand_motion,
        contact_step=args.contact_step,
        calibration=run_dir,
        hand=hand,
        iterations=args.iterations,
        runtime=args.runtime,
    )


def _print_header(args, out: dict, config: dict, tool, new_tool, res: dict) -> None:
    from kinefuse.objects import config_tool_names, is_tool_family

    how = ""
    if args.mode == "sequential":
        how = f", init {args.init}, recovery {'on' if args.recovery else 'off'}"
        how += f", hand motion {'on' if args.hand_motion else 'off'}"
        how += f", contact step {'on' if args.contact_step else 'off'}"
        how += f", {next(iter(res.values()))['iterations']} iteration(s) per update, {args.runtime} runtime"
        how += f", calibration {next(iter(res.values()))['calibration']}"
    print(
        f"{args.mode} evaluation of {args.run} ({out['encoder']}) on {args.data} [{args.split}]{how}",
        file=sys.stderr,
    )
    trained = ", ".join(config_tool_names(config))
    seen = "seen in training" if new_tool is None else "unseen: not among the training tools"
    print(f"tool evaluated: {tool.name} ({seen}; trained on {trained})", file=sys.stderr)
    if new_tool and not is_tool_family(config):
        print(f"new tool (--new-tool): {new_tool}", file=sys.stderr)


def _print_errors(args, res: dict) -> None:
    from kinefuse.tracktools.offline import ERROR_COLUMNS, ERROR_LEGEND

    seq = args.mode == "sequential"
    reg = seq and args.init == "register"
    pos_h, axis_h, roll_h, ang_h = ERROR_COLUMNS  # the words of `kinefuse demo`'s table
    print(ERROR_LEGEND, file=sys.stderr)
    print(
        f"{'occl.':>6} {pos_h:>12} {axis_h:>15} {roll_h:>10} {ang_h:>14} {'ADD cm':>8} "
        f"{'ADD-S cm':>9} {'AUC %':>6}"
        + (f" {'diverged':>8} {'div fr.':>7} {'lost P':>6} {'lost R':>6} {'caught':>7}" if seq else "")
        + (f" {'reg ok':>6} {'reg s':>6}" if reg else ""),
        file=sys.stderr,
    )
    for r, m in res.items():
        cells = (
            f"{m['pos_cm']:>12.3f} {m['axis_deg']:>15.2f} {m['roll_deg']:>10.2f} {m['ang_deg']:>14.2f} "
            f"{m['add_cm']:>8.3f} {m['adds_cm']:>9.3f} {m['adds_auc']:>6.1f}"
        )
        if seq:
            cells += f" {m['diverged_share']:>8.0%} {m['diverged_frames_share']:>7.0%}"
            cells += f" {_pct(m['lost_precision']):>6} {_pct(m['lost_recall']):>6}"
            cells += f" {m['diverged_events_flagged']:>3}/{m['diverged_events']:<3}"  # losses with a "lost"
        if reg:
            cells += f" {_pct(m['register_success']):>6} {m['register_ms'] / 1e3:>6.2f}"
        label = "unref." if r == "hypothesis" else r if args.mode == "components" else f"{float(r):.0%}"
        print(f"{label:>6} {cells}", file=sys.stderr)
    if seq:
        for line in status_table(res) + window_table(res):
            print(line, file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from kinefuse.data.dataset import FrameDataset
    from kinefuse.eval.evaluate import run_hand
    from kinefuse.models.checkpoint import load_run
    from kinefuse.objects import config_tool_names
    from kinefuse.track.pretrained import pretrained

    ratios = _ratios(args.occlusion)
    _check_flags(args)
    zero = tuple(m for m in args.zero_haptics.split(",") if m)
    run_dir = pretrained(args.run)
    model, config = load_run(run_dir)
    tool, new_tool = data_tool(config, args.data, args.split, args.new_tool)
    hand = run_hand(model, config, args.data, args.run)
    frames = FrameDataset(args.data, split=args.split)
    res = _evaluate(args, model, run_dir, frames, tool, hand, ratios, zero)
    out = {
        "run": args.run,
        "encoder": config["model"]["encoder"],
        "mode": args.mode,
        "split": args.split,
        "zero_haptics": list(zero),
        "tool": tool.name,
        "tool_seen": new_tool is None,
        "trained_tool": config["tool"],
        "trained_tools": config_tool_names(config),
        "hand": hand.name,
        **(
            {
                "init": args.init,
                "recovery": args.recovery,
                "hand_motion": args.hand_motion,
                "contact_step": args.contact_step,
                "runtime": args.runtime,
            }
            if args.mode == "sequential"
            else {}
        ),
        "results": res,
    }
    if args.json:
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
    _print_header(args, out, config, tool, new_tool, res)
    _print_errors(args, res)
    return 0
