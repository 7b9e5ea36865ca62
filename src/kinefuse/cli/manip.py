"""`kinefuse manip train|evaluate|tolerance`: the tool-tip reorientation task (docs/manipulation.md).

kinefuse manip train --out DIR [--timesteps N] [--envs 4] [--seed 0] [--resume]
                     [--pose-source noise-range:CM,DEG --asymmetric --init POLICY]   (pose-robust)
kinefuse manip evaluate [--policy reorient-cpu] --pose-source gt|noise:CM,DEG|tracker[-open]:CHECKPOINT
                        [--tool NAME|MESH] [--occlusion R] [--episodes 5] [--seeds 3] [--json]
    The environment's tool and hand are a tracker checkpoint's (its config.json), else the pencil and our
    hand; --tool sets the tool (a tracker of another tool is refused). A policy trained for another hand is
    refused.
kinefuse manip tolerance [--policy reorient-cpu] --out PNG [--episodes 4] [--mark NAME=CM,DEG ...]
"""

from __future__ import annotations

import argparse
import json
import sys

DEFAULT_POLICY = "reorient-cpu"


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "manip",
        help="downstream manipulation: train and evaluate the PPO policy",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ms = p.add_subparsers(dest="manip_command", metavar="ACTION")
    ms.required = True
    t = ms.add_parser("train", help="train the PPO policy (on ground-truth poses unless --pose-source)")
    t.add_argument("--out", required=True, help="policy folder")
    t.add_argument(
        "--timesteps", type=int, default=None, help="environment steps (default: the shipped policy's)"
    )
    t.add_argument("--envs", type=int, default=None, help="parallel environments (default 4)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--resume", action="store_true", help="continue the run in --out")
    t.add_argument(
        "--pose-source",
        default="gt",
        help="what the actor sees: gt (default) or noise-range:CM,DEG (pose-robust)",
    )
    t.add_argument("--asymmetric", action="store_true", help="the critic also sees the true pose")
    t.add_argument("--init", default=None, help="warm start from a policy folder or shipped name")
    e = ms.add_parser("evaluate", help="successes per episode under a pose source")
    e.add_argument(
        "--policy", default=DEFAULT_POLICY, help=f"policy folder or shipped name ({DEFAULT_POLICY})"
    )
    e.add_argument(
        "--pose-source",
        required=True,
        help="gt | noise:CM,DEG | tracker:CHECKPOINT (re-registers when lost) | tracker-open:CHECKPOINT "
        "(open loop)",
    )
    e.add_argument(
        "--tool",
        default=None,
        help="the environment's tool: a built-in name or a mesh file (.obj/.stl/.ply/.glb/.gltf, metres); "
        "default: a tracker checkpoint's, else the pencil",
    )
    e.add_argument("--occlusion", type=float, default=0.0, help="synthetic occlusion ratio (tracker sources)")
    e.add_argument("--episodes", type=int, default=5, help="episodes per seed")
    e.add_argument("--seeds", type=int, default=3)
    e.add_argument("--max-steps", type=int, default=300, help="control steps per episode")
    e.add_argument("--json", action="store_true", help="print the result as JSON")
    o = ms.add_parser("tolerance", help="success versus injected pose error (a heat map)")
    o.add_argument("--policy", default=DEFAULT_POLICY)
    o.add_argument("--out", required=True, help="PNG path (a JSON of the grid is written beside it)")
    o.add_argument("--episodes", type=int, default=4, help="episodes per grid cell")
    o.add_argument("--mark", action="append", default=[], help="NAME=CM,DEG: a tracker's mean error to mark")
    return p


def _mark(s: str) -> tuple[str, tuple[float, float]]:
    from kinefuse.errors import InputError

    name, _, v = s.partition("=")
    try:
        cm, deg = (float(x) for x in v.split(","))
    except ValueError:
        raise InputError(f"--mark {s!r}: expected NAME=CM,DEG") from None
    return name, (cm, deg)


def run(args: argparse.Namespace) -> int:
    from kinefuse.control.policy import load_policy

    if args.manip_command == "train":
        from kinefuse.control.policy import PPOConfig, train_policy
        from kinefuse.fileio import check_output_dir

        check_output_dir(args.out)
        kw = {
            "seed": args.seed,
            "pose_source": args.pose_source,
            "asymmetric": args.asymmetric,
            "init": args.init,
        }
        if args.timesteps is not None:
            kw["timesteps"] = args.timesteps
        if args.envs is not None:
            kw["n_envs"] = args.envs
        train_policy(
            args.out, PPOConfig(**kw), resume=args.resume, command=" ".join(["kinefuse", *sys.argv[1:]])
        )
        return 0
    policy, meta = load_policy(args.policy)
    if args.manip_command == "evaluate":
        from kinefuse.control.evaluate import evaluate_source

        tool = None
        if args.tool is not None:
            from kinefuse.objects import check_tool_spec

            tool = check_tool_spec(args.tool, "--tool")
        r = evaluate_source(
            policy, args.pose_source, args.occlusion, args.episodes, args.seeds, args.max_steps, tool=tool
        )
        if args.json:
            print(json.dumps(r))
        else:
            print(
                f"{args.pose_source} at {args.occlusion:.0%} occlusion: {r['successes_mean']:.2f} "
                f"+- {r['successes_std']:.2f} successes / episode ({args.seeds} seeds x {args.episodes} "
                f"episodes; tool lost in {r['lost_share']:.0%}; mean pose error {r['pose_error_cm']:.2f} cm, "
                f"{r['pose_error_deg']:.1f} deg)"
            )
        return 0
    from pathlib import Path

    from kinefuse.control.evaluate import plot_tolerance, tolerance_grid
    from kinefuse.fileio import atomic_write_json

    marks = dict(_mark(m) for m in args.mark)
    tol = tolerance_grid(policy, episodes=args.episodes)
    png = plot_tolerance(tol, args.out, marks)
    atomic_write_json(Path(args.out).with_suffix(".json"), {**tol, "marks": marks})
    print(f"tolerance grid -> {png}")
    return 0
