"""`kinefuse track --episode FILE.h5|FILE.mcap|BAG_DIR --checkpoint NAME|PATH --out DIR`: track offline.

The episode is an HDF5 file in the documented schema (docs/dataset.md) or a ROS 2 recording (an MCAP file or
a rosbag2 folder; topics per `--topics MAP`, see docs/ros.md). Tracking starts from the first ground-truth
pose (or a recording's initial-pose topic). The tool is the checkpoint's (from its config.json); an episode of
another tool is refused unless --new-tool; a recording records no tool: --tool names it (needed for a
checkpoint trained on several tools). Writes the same outputs as `kinefuse demo`: table, video, error
plot, Rerun recording, and summary.json with the proxy metrics (temporal jitter in mm, tracking failures).
"""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("track", help="track a recorded episode with one checkpoint", description=__doc__)
    p.add_argument("--episode", required=True, help="episode file (.h5), ROS 2 .mcap file or rosbag2 folder")
    p.add_argument("--topics", help="topic map (YAML or JSON) of a ROS 2 recording; default: docs/ros.md")
    p.add_argument(
        "--jump-mm",
        type=float,
        default=None,
        help="a frame-to-frame position jump above this (mm, > 0) counts as a tracking failure (default 10)",
    )
    p.add_argument("--tag", help="AprilTag plate (JSON, docs/ros.md): report errors against the tag's pose")
    p.add_argument(
        "--checkpoint", required=True, help="shipped checkpoint name (e.g. kinefuse-cpu) or run folder"
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--new-tool",
        action="store_true",
        help="track an episode of another tool than the checkpoint's, with the episode's tool "
        "(default: refused)",
    )
    p.add_argument(
        "--tool",
        help="the tool of a ROS recording (it records none): a built-in name, variant:N or a mesh file; "
        "default the checkpoint's; needed for a checkpoint trained on several tools",
    )
    return p


def run(args: argparse.Namespace) -> int:
    from kinefuse.fileio import check_output_dir
    from kinefuse.tracktools.demo import run_track

    check_output_dir(args.out)
    s = run_track(
        args.episode,
        args.checkpoint,
        args.out,
        topics=args.topics,
        jump_mm=args.jump_mm,
        tag=args.tag,
        new_tool=args.new_tool,
        tool_spec=args.tool,
    )
    print(s["table"])
    return 0
