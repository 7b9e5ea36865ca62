"""`kinefuse bench generate|model|train|track|manip`: speed and memory benchmarks (not tests).

Each benchmark is a function `bench(preset: str, args) -> dict` living beside the code it measures; this
module only dispatches. Adding a benchmark is one line in BENCHES.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

# name -> "module:function"
BENCHES: dict[str, str] = {
    "generate": "kinefuse.data.bench:bench_generate",
    "model": "kinefuse.models.bench:bench_model",
    "train": "kinefuse.train.bench:bench_train",
    "track": "kinefuse.tracktools.bench:bench_track",
    "manip": "kinefuse.control.bench:bench_manip",
}


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("bench", help="speed and memory benchmarks", description=__doc__)
    p.add_argument("what", help="which benchmark: " + ", ".join(BENCHES) if BENCHES else "which benchmark")
    p.add_argument("--preset", default="cpu", help="model preset (smoke, cpu, paper); default cpu")
    p.add_argument("--json", action="store_true", help="machine-readable figures on stdout")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (for tests)")
    p.add_argument(
        "--iterations",
        type=int,
        default=None,
        help="track: refinement passes per update (default: the shipped checkpoints' calibration's, 1; the "
        "paper's is 2)",
    )
    p.add_argument(
        "--interleaved",
        action="store_true",
        help="track: time every configuration in this one process, updated in turn (default: one process "
        "per configuration, one after the other, as a robot runs one tracker)",
    )
    p.add_argument(
        "--only", metavar="NAME/TAG", help="track: time this one configuration (e.g. kinefuse/fp32)"
    )
    return p


def run(args: argparse.Namespace) -> int:
    from kinefuse.errors import InputError

    if args.what not in BENCHES:
        known = ", ".join(BENCHES) or "none"
        raise InputError(f"bench {args.what!r}: unknown benchmark (choose from {known})")
    module, func = BENCHES[args.what].split(":")
    result = getattr(importlib.import_module(module), func)(args.preset, args)
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        for key, value in result.items():
            print(f"{key:>32}: {value}", file=sys.stderr)
    return 0
