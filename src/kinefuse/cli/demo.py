"""`kinefuse demo [--out DIR] [--occlusion R] [--seed S]`: the main job.

Simulates a new occluded in-hand reorientation episode of the checkpoints' tool (from their config.json: the
pencil for the shipped ones, a user's mesh for runs trained on one), tracks it with the V-only and KineFuse
checkpoints (shipped by default; `--tool` names another tool, needed when both were trained on several),
prints a table (position and angular error per model, Hz; below it the share of "ok" updates and of those
within 2 cm and 20 deg of long axis) and writes a
side-by-side video, an error-versus-step plot and a Rerun recording (`rerun DIR/tracking.rrd`). Two
checkpoints trained on different tools are refused.
"""

from __future__ import annotations

import argparse
import sys


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "demo", help="simulate an occluded episode and track it with V-only and KineFuse", description=__doc__
    )
    p.add_argument("--out", default="out/demo-track", help="output folder (default out/demo-track)")
    p.add_argument(
        "--occlusion", type=float, default=0.3, help="synthetic occlusion of the tool region (0.3)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated episode")
    p.add_argument("--frames", type=int, default=200, help="frames to simulate (default 200)")
    p.add_argument("--size", default="640x480", help="image size WxH (default 640x480)")
    p.add_argument("--vonly", default="vonly-held-cpu", help="V-only checkpoint name or run folder")
    p.add_argument("--kinefuse", default="kinefuse-held-cpu", help="KineFuse checkpoint name or run folder")
    p.add_argument(
        "--tool",
        help="tool to simulate: a built-in name, variant:N or a mesh file (default the checkpoints'; needed "
        "when both were trained on several tools)",
    )
    return p


def run(args: argparse.Namespace) -> int:
    from kinefuse.errors import InputError
    from kinefuse.tracktools.demo import run_demo

    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise InputError(f"--size {args.size!r}: expected WxH, e.g. 640x480") from None
    if args.frames < 2:
        raise InputError(f"--frames {args.frames}: need at least 2")
    from kinefuse.fileio import check_output_dir

    check_output_dir(args.out)
    s = run_demo(
        args.out,
        args.occlusion,
        args.seed,
        args.frames,
        w,
        h,
        {"vonly": args.vonly, "kinefuse": args.kinefuse},
        log=lambda m: print(m, file=sys.stderr),
        tool_spec=args.tool,
    )
    print(s["table"])
    print(
        f"kinefuse demo: {args.out}/tracking.mp4, errors.png, tracking.rrd (rerun {args.out}/tracking.rrd); "
        f"{s['total_wall_s']:.0f} s",
        file=sys.stderr,
    )
    return 0
