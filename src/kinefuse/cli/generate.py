"""`kinefuse generate`: simulate in-hand episodes and write a dataset folder (docs/dataset.md).

Examples:
    kinefuse generate --out data/tiny --episodes 2 --frames 20 --width 160 --height 120
    kinefuse generate --preset paper-data --out data/paper --workers 2
    kinefuse generate --preset hard --out data/hard --workers 2   # held motion, hidden windows
"""

from __future__ import annotations

import argparse
import json
import sys

from kinefuse.errors import InputError

# defaults of the flags a --preset may set (None on the command line = not given)
_DEFAULTS = dict(
    episodes=None,
    frames=None,
    occluders="none",
    objects=("pencil",),
    val_episodes=0,
    test_episodes=0,
    occluded_fraction=1.0 / 3.0,
    motion="guided",
    seed=0,
)


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from kinefuse.config import DATA_PRESETS
    from kinefuse.data.generate import OCCLUDER_CHOICES

    p = sub.add_parser(
        "generate",
        help="simulate episodes into a dataset folder",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, help="dataset folder (created; must be empty unless --resume)")
    p.add_argument(
        "--preset",
        choices=sorted(DATA_PRESETS),
        help="a whole dataset: paper-data (the paper's) or hard (held motion, hidden windows; "
        "docs/simulation.md, 'The hard benchmark'); flags given override the preset's",
    )
    p.add_argument("--episodes", type=int, help="training episodes")
    p.add_argument("--frames", type=int, help="frames per episode")
    p.add_argument("--val-episodes", type=int, help="validation episodes (own seed stream); default 0")
    p.add_argument("--test-episodes", type=int, help="held-out test episodes (own seed stream); default 0")
    p.add_argument(
        "--occluders",
        choices=OCCLUDER_CHOICES,
        help="none (default), physical (static primitives), mixed (a share physical, the rest clean), "
        "windows (hidden windows: a moving occluder hides the tool 1-2 times per episode) or mixed-windows",
    )
    p.add_argument(
        "--occluded-fraction",
        type=float,
        help="with mixed and mixed-windows: share of occluded episodes (default 1/3)",
    )
    p.add_argument(
        "--objects",
        help="comma-separated tools, used in turn: built-in names (pencil, screwdriver, marker), "
        "procedural variants variant:N (N >= 0, a seeded tool family) or mesh files (.obj, .stl, .ply, .glb, "
        ".gltf); default pencil. docs/dataset.md, 'Bring your own tool' and 'A family of tools'",
    )
    p.add_argument(
        "--tool-scale",
        type=float,
        default=1.0,
        help="the mesh files' units in metres (0.001 for millimetres; default 1)",
    )
    p.add_argument(
        "--tool-symmetry",
        choices=("none", "axis"),
        help="the mesh files' symmetry: none (default) or axis (round about the long axis)",
    )
    p.add_argument("--seed", type=int, help="dataset seed (default 0, or the preset's)")
    p.add_argument("--workers", type=int, default=1, help="parallel processes (default 1)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    p.add_argument("--width", type=int, default=640, help="image width, px (default 640)")
    p.add_argument("--height", type=int, default=480, help="image height, px (default 480)")
    p.add_argument("--fps", type=float, default=30.0, help="camera rate, Hz (default 30)")
    p.add_argument("--motion", help="motion source: guided (default) or held")
    p.add_argument("--no-depth-noise", action="store_true", help="clean metric depth (no sensor model)")
    p.add_argument(
        "--hand-urdf", help="URDF of another hand (default: ours); docs/hand.md, 'Bring your own hand'"
    )
    p.add_argument(
        "--hand-sensing", help="its sensing file (default: <urdf stem>.sensing.json, else inferred)"
    )
    p.add_argument(
        "--palm", help="its palm link, when that is not the URDF root (links above it are left out)"
    )
    from kinefuse.cli.hand import add_package_path_argument

    add_package_path_argument(p)
    p.add_argument(
        "--drop-retries",
        type=int,
        default=2,
        help="re-simulate an episode that drops the tool with the next seed draw, up to N times (default 2)",
    )
    p.add_argument("--shard", help="k/n: do only episodes j with j %% n == k (one machine of n)")
    p.add_argument("--json", action="store_true", help="machine-readable summary on stdout")
    return p


def _shard(text: str | None) -> tuple[int, int]:
    if text is None:
        return (0, 1)
    try:
        k, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise InputError(f"--shard: expected k/n (e.g. 0/4), got {text!r}") from None
    return (k, n)


def run(args: argparse.Namespace) -> int:
    from kinefuse.config import DATA_PRESETS
    from kinefuse.data.generate import generate

    values = dict(_DEFAULTS)
    if args.preset:
        values.update(DATA_PRESETS[args.preset])
    given = {
        "episodes": args.episodes,
        "frames": args.frames,
        "occluders": args.occluders,
        "objects": tuple(s.strip() for s in args.objects.split(",")) if args.objects is not None else None,
        "val_episodes": args.val_episodes,
        "test_episodes": args.test_episodes,
        "occluded_fraction": args.occluded_fraction,
        "motion": args.motion,
        "seed": args.seed,
    }
    values.update({k: v for k, v in given.items() if v is not None})
    for name in ("episodes", "frames"):
        if values[name] is None:
            raise InputError(f"--{name}: required (or use --preset)")
    summary = generate(
        args.out,
        workers=args.workers,
        resume=args.resume,
        width=args.width,
        height=args.height,
        fps=args.fps,
        depth_noise=not args.no_depth_noise,
        hand_urdf=args.hand_urdf,
        hand_sensing=args.hand_sensing,
        hand_palm=args.palm,
        package_path=tuple(args.package_path),
        drop_retries=args.drop_retries,
        tool_scale=args.tool_scale,
        tool_symmetry=args.tool_symmetry,
        shard=_shard(args.shard),
        **values,
    )
    c = summary["manifest"]["counts"]
    print(
        f"{args.out}: {c['episodes']} episodes, {c['frames']} frames ({c['clean_frames']} clean, "
        f"{c['occluded_frames']} occluded); {summary['generated']} generated, {summary['reused']} reused, "
        f"{summary['frames_per_s']:.1f} frames/s",
        file=sys.stderr,
    )
    g = summary["grasp"]
    if g["contact_share_mean"] is not None:
        print(
            f"grasp: {g['dropped_episodes']} of {g['episodes']} episodes dropped the tool "
            f"({g['retried_episodes']} retried); hand-tool contact in {100 * g['contact_share_mean']:.0f} % "
            f"of frames (lowest episode {100 * g['contact_share_min']:.0f} %), fingertip contact in "
            f"{100 * g['tip_contact_share_mean']:.0f} %"
            + (f"; dropped: {', '.join(g['dropped'])}" if g["dropped"] else ""),
            file=sys.stderr,
        )
    if args.json:
        out = {k: v for k, v in summary.items() if k != "manifest"}
        out["counts"] = c
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
    return 0
