"""`kinefuse track --episode FILE.h5 --checkpoint NAME|PATH --out DIR`: track a recorded episode offline.

The episode is ours or a user's in the documented schema (docs/dataset.md); tracking starts from its first
ground-truth pose. Writes the same outputs as `kinefuse demo`: table, video, error plot, Rerun recording.
"""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("track", help="track a recorded episode with one checkpoint", description=__doc__)
    p.add_argument("--episode", required=True, help="episode file (.h5)")
    p.add_argument(
        "--checkpoint", required=True, help="shipped checkpoint name (e.g. kinefuse-cpu) or run folder"
    )
    p.add_argument("--out", required=True, help="output folder")
    return p


def run(args: argparse.Namespace) -> int:
    from kinefuse.data.io import check_output_dir
    from kinefuse.track.demo import run_track

    check_output_dir(args.out)
    s = run_track(args.episode, args.checkpoint, args.out)
    print(s["table"])
    return 0
