"""`kinefuse evaluate --run RUN --data DIR --mode perframe|sequential [--occlusion 0,0.1,...] [--json]`.

Scores one trained model on the held-out split: per-frame refinement from perturbed hypotheses, or open-loop
sequential tracking, at each synthetic occlusion ratio (the same masks and hypotheses for every model).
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
    p.add_argument("--frames", type=int, default=200, help="per-frame mode: frames scored (default 200)")
    p.add_argument(
        "--zero-haptics", default="", help="modalities zeroed at inference: proprio, ft, contact, all"
    )
    p.add_argument("--json", action="store_true", help="machine-readable results on stdout")
    return p


def run(args: argparse.Namespace) -> int:
    from kinefuse.data.dataset import FrameDataset
    from kinefuse.eval.evaluate import load_run, perframe, perframe_components, sequential
    from kinefuse.objects import get_tool

    ratios = _ratios(args.occlusion)
    zero = tuple(m for m in args.zero_haptics.split(",") if m)
    from kinefuse.track.pretrained import pretrained

    model, config = load_run(pretrained(args.run))
    tool = get_tool(config["tool"])
    frames = FrameDataset(args.data, split=args.split)
    if args.mode == "perframe":
        res = perframe(model, frames, tool, ratios, args.frames, zero, progress=True)
    elif args.mode == "components":
        res = perframe_components(model, frames, tool, args.frames, zero, progress=True)
    else:
        res = sequential(model, frames.episodes, tool, ratios, zero, progress=True)
    out = {
        "run": args.run,
        "encoder": config["model"]["encoder"],
        "mode": args.mode,
        "split": args.split,
        "zero_haptics": list(zero),
        "results": res,
    }
    if args.json:
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
    print(
        f"{args.mode} evaluation of {args.run} ({out['encoder']}) on {args.data} [{args.split}]",
        file=sys.stderr,
    )
    seq = args.mode == "sequential"
    print(
        f"{'occl.':>6} {'pos cm':>8} {'ang deg':>8} {'axis deg':>8} {'roll deg':>8} {'ADD cm':>8} "
        f"{'ADD-S cm':>9} {'AUC %':>6}" + (f" {'diverged':>8}" if seq else ""),
        file=sys.stderr,
    )
    for r, m in res.items():
        cells = (
            f"{m['pos_cm']:>8.3f} {m['ang_deg']:>8.2f} {m['axis_deg']:>8.2f} {m['roll_deg']:>8.2f} "
            f"{m['add_cm']:>8.3f} {m['adds_cm']:>9.3f} {m['adds_auc']:>6.1f}"
        )
        if seq:
            cells += f" {m['diverged_share']:>8.0%}"
        label = "unref." if r == "hypothesis" else r if args.mode == "components" else f"{float(r):.0%}"
        print(f"{label:>6} {cells}", file=sys.stderr)
    return 0
