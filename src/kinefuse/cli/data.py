"""`kinefuse data show|stats|check|index|merge|export`: look at a dataset folder (docs/dataset.md), merge
dataset folders, export to ROS 2.

Examples:
    kinefuse data show data/tiny --episode 0 --out sheet.png
    kinefuse data show data/tiny --episode test_00001 --out episode.mp4
    kinefuse data stats data/tiny --json
    kinefuse data check data/tiny          # manifest checksums and full validation of every file
    kinefuse data index data/merged        # rebuild manifest.json from the files (e.g. after merging shards)
    kinefuse data merge data/hard data/d120 --out data/hard+d120   # one folder, each episode under a prefix
    kinefuse data export data/tiny --episode test_00000 --format mcap --out test_00000.mcap  # ROS 2
"""

from __future__ import annotations

import argparse
import json
import sys

from tqdm import tqdm


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "data",
        help="show, summarise, check, index, merge or export (ROS 2) dataset folders",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    cmds = p.add_subparsers(dest="data_command", metavar="ACTION")
    cmds.required = True
    s = cmds.add_parser("show", help="contact sheet (.png) or video (.mp4) of one episode")
    s.add_argument("dir", help="dataset folder (or one episode file)")
    s.add_argument("--episode", help="position in the manifest, episode id (train_00003) or file name")
    s.add_argument("--out", required=True, help="FILE.png (contact sheet) or FILE.mp4 (video)")
    s.add_argument("--frames", type=int, default=4, help="frames on the contact sheet (default 4)")
    s = cmds.add_parser("stats", help="counts, motion ranges, visibility, contacts, forces, drops")
    s.add_argument("dir", help="dataset folder")
    s.add_argument(
        "--verify",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="check every file's sha256 against the manifest first (default; --no-verify skips it)",
    )
    s.add_argument("--json", action="store_true", help="machine-readable figures on stdout")
    s = cmds.add_parser("check", help="verify checksums and validate every episode file")
    s.add_argument("dir", help="dataset folder")
    s.add_argument("--json", action="store_true", help="machine-readable result on stdout")
    s = cmds.add_parser("index", help="rebuild manifest.json by scanning the episode files")
    s.add_argument("dir", help="dataset folder")
    s = cmds.add_parser("merge", help="merge dataset folders into a new one (episodes hard-linked, prefixed)")
    s.add_argument("dirs", nargs="+", help="two or more dataset folders")
    s.add_argument("--out", required=True, help="the merged folder (new or empty)")
    s.add_argument("--prefix", nargs="+", help="one per folder (default: each folder's name)")
    s = cmds.add_parser("export", help="one episode as a ROS 2 recording (MCAP file or rosbag2 folder)")
    s.add_argument("dir", help="dataset folder (or one episode file)")
    s.add_argument("--episode", help="position in the manifest, episode id (train_00003) or file name")
    s.add_argument("--format", default="mcap", choices=("mcap", "rosbag2"), help="FILE.mcap or a bag folder")
    s.add_argument(
        "--depth-encoding",
        default="32FC1",
        choices=("32FC1", "16UC1"),
        help="32FC1 metres (lossless, default) or 16UC1 millimetres (as a RealSense records)",
    )
    s.add_argument("--out", required=True, help="FILE.mcap (--format mcap) or a new folder (rosbag2)")
    s.add_argument(
        "--tag-plate",
        help="draw an AprilTag plate on the tool: 'auto' or a plate file (JSON); writes FILE.tag.json",
    )
    return p


def run(args: argparse.Namespace) -> int:
    from kinefuse.data import io
    from kinefuse.data.show import show_episode
    from kinefuse.data.stats import dataset_stats, format_stats

    if args.data_command == "show":
        out = show_episode(args.dir, args.episode, args.out, n_frames=args.frames)
        print(f"wrote {out}", file=sys.stderr)
    elif args.data_command == "stats":
        stats = dataset_stats(args.dir, verify=args.verify)
        print(format_stats(stats), file=sys.stderr)
        if args.json:
            json.dump(stats, sys.stdout, indent=2)
            sys.stdout.write("\n")
    elif args.data_command == "check":
        manifest = io.check_manifest(args.dir, checksums=True)
        for e in tqdm(manifest["episodes"], desc="validate", unit="episode", file=sys.stderr):
            io.verify_episode(f"{args.dir}/{e['file']}")
        c = manifest["counts"]
        print(f"{args.dir}: OK, {c['episodes']} episodes, {c['frames']} frames", file=sys.stderr)
        if args.json:
            json.dump({"ok": True, "counts": c}, sys.stdout, indent=2)
            sys.stdout.write("\n")
    elif args.data_command == "export":
        if args.tag_plate is None:
            from kinefuse.data.ros import export_episode

            out = export_episode(args.dir, args.episode, args.out, args.format, args.depth_encoding)
        else:
            from kinefuse.tracktools.apriltag import export_episode_with_plate

            out = export_episode_with_plate(
                args.dir, args.episode, args.out, args.format, args.depth_encoding, args.tag_plate
            )
        print(f"wrote {out}", file=sys.stderr)
    elif args.data_command == "merge":
        from kinefuse.data.merge import merge_datasets

        m = merge_datasets(args.dirs, args.out, args.prefix)
        c = m["counts"]["by_split"]
        split_counts = ", ".join(f"{c[s]['episodes']} {s}" for s in c)
        print(f"{args.out}: {m['counts']['episodes']} episodes ({split_counts}) merged", file=sys.stderr)
    elif args.data_command == "index":
        m = io.write_manifest(args.dir)
        print(f"{args.dir}: manifest of {m['counts']['episodes']} episodes written", file=sys.stderr)
    return 0
