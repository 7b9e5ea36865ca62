"""`kinefuse experiment --preset smoke|cpu|paper --out DIR [--seeds 3] [--encoders ...]`.

Runs the whole comparison (generate, train every model for every seed, evaluate, ablate, report) with a stage
cache: running the same command again skips what is done and valid, and resumes a killed training stage.
"""

from __future__ import annotations

import argparse
import sys


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from kinefuse.config import EXPERIMENT_PRESETS
    from kinefuse.models.registry import encoder_names

    p = sub.add_parser(
        "experiment", help="the paper's experiments end to end, with a report", description=__doc__
    )
    p.add_argument("--preset", required=True, choices=tuple(EXPERIMENT_PRESETS))
    p.add_argument("--out", required=True, help="experiment folder (stage cache and report)")
    p.add_argument("--seeds", type=int, default=3, help="training seeds per model (default 3)")
    p.add_argument(
        "--encoders", default=",".join(encoder_names()), help="comma-separated; V-only is always included"
    )
    p.add_argument(
        "--with-manipulation",
        action="store_true",
        help="add Table II: the reorientation policy driven by each tracker (docs/manipulation.md)",
    )
    p.add_argument(
        "--policy", default="reorient-cpu", help="manipulation policy folder or shipped name (reorient-cpu)"
    )
    p.add_argument(
        "--stages",
        default=None,
        help="comma-separated glob patterns of the stages this process runs (e.g. 'manip-*'; default all): "
        "processes or machines sharing --out split the work; the report is written by a run that finds "
        "every stage done",
    )
    return p


def run(args: argparse.Namespace) -> int:
    from kinefuse.experiment.pipeline import run_experiment
    from kinefuse.fileio import check_output_dir

    check_output_dir(args.out)
    encoders = tuple(e for e in args.encoders.split(",") if e)
    if args.with_manipulation:
        from kinefuse.control.policy import resolve_policy

        resolve_policy(args.policy)  # fail before hours of work
    stages = tuple(s for s in args.stages.split(",") if s) if args.stages is not None else None
    report = run_experiment(
        args.preset,
        args.out,
        args.seeds,
        encoders,
        manipulation=args.with_manipulation,
        policy=args.policy,
        stages=stages,
    )
    if report.get("left"):
        print(
            f"kinefuse experiment: {len(report['left'])} stage(s) not selected by --stages and not done "
            f"({', '.join(report['left'][:4])}{', ...' if len(report['left']) > 4 else ''}); "
            "no report yet: run again without --stages once they are",
            file=sys.stderr,
        )
        return 0
    print(
        f"kinefuse experiment: report in {args.out}/report.md ({report['wall_s_total_this_call']:.0f} s)",
        file=sys.stderr,
    )
    return 0
