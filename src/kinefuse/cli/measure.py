"""`kinefuse measure RUN --data DATASET [--split test] [--episodes 4] [--frames 60] [--occlusion 0 0.5]
[--json OUT.json] [--carry]`.

Measures the tracker's confidence, registration and recovery on held-out episodes, or with `--carry` alone
what the hand motion assumes, on the true poses (`kinefuse.tracktools.measure`, whose docstring says what
each figure is; docs/tracking.md). Prints one line per occlusion (per horizon with `--carry`); `--json`
writes the figures to a file.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "measure", help="measure the tracker's confidence, registration and recovery", description=__doc__
    )
    p.add_argument("run", help="run folder or shipped checkpoint name")
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--split", default="test", help="split to measure on (default test)")
    p.add_argument("--episodes", type=int, default=4, help="episodes (default 4)")
    p.add_argument("--frames", type=int, default=60, help="frames per episode (default 60)")
    p.add_argument(
        "--occlusion", type=float, nargs="+", default=[0.0, 0.5], help="synthetic occlusions (default 0 0.5)"
    )
    p.add_argument("--json", type=Path, default=None, help="write the figures to this JSON file")
    p.add_argument(
        "--carry", action="store_true", help="only the hand-motion check on the true poses (no network)"
    )
    return p


def run(args: argparse.Namespace) -> int:
    import torch

    from kinefuse.fileio import atomic_write_json
    from kinefuse.tracktools.measure import carry, measure

    torch.set_num_threads(1)
    if args.carry:
        out = carry(args.run, args.data, args.split, args.episodes)
    else:
        out = measure(args.run, args.data, args.split, args.episodes, args.frames, args.occlusion)
    if args.json:
        atomic_write_json(args.json, out)
    return 0
