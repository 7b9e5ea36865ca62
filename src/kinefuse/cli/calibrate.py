"""`kinefuse calibrate RUN --data DATASET [--episodes 3] [--every 3] [--iterations 1] [--diverged-data D2]`.

Fits a checkpoint's tracking confidence (the score, the status thresholds, the hand, contact and flip bounds,
and with `--diverged-data` the status's divergence model) on validation episodes and stores it as
RUN/tracking.json, beside the tracker options it was fitted for (`kinefuse.tracktools.calibrate`, whose
docstring says how; docs/tracking.md). RUN is a run folder or a shipped checkpoint's name (its folder is then
rewritten).
"""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "calibrate", help="fit a checkpoint's tracking confidence (RUN/tracking.json)", description=__doc__
    )
    p.add_argument("run", help="run folder or shipped checkpoint name")
    p.add_argument("--data", required=True, help="dataset folder (its val split is used)")
    p.add_argument("--episodes", type=int, default=3, help="validation episodes (default 3)")
    p.add_argument("--every", type=int, default=3, help="use every N-th frame (default 3)")
    p.add_argument("--max-frames", type=int, default=None, help="frames per episode (default all)")
    p.add_argument(
        "--iterations",
        type=int,
        default=1,
        help="refinement passes per update the thresholds are fitted for, the tracker's default after (1)",
    )
    p.add_argument(
        "--diverged-data",
        default=None,
        help="dataset whose val episodes the tracker runs on to fit the status's divergence model "
        "(other episodes than --data's; ~12 min for 40 episodes on a 2-core CPU); default: none",
    )
    p.add_argument("--diverged-episodes", type=int, default=40, help="its validation episodes (default 40)")
    return p


def run(args: argparse.Namespace) -> int:
    from kinefuse.tracktools.calibrate import calibrate

    calibrate(
        args.run,
        args.data,
        args.episodes,
        args.every,
        args.max_frames,
        iterations=args.iterations,
        diverged_data=args.diverged_data,
        diverged_episodes=args.diverged_episodes,
        progress=True,
    )
    return 0
