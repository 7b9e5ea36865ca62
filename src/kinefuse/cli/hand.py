"""`kinefuse hand [--urdf PATH] [--sensing PATH] [--palm LINK] [--package-path DIR] [--json]`: a HandSpec.

Shows the fingers, each finger's joints with limits, the sensing layout (F/T joints, contact sensors) and the
finger-pair feature table. `--json` prints the same as JSON on stdout.
"""

from __future__ import annotations

import argparse
import json
import sys


def add_package_path_argument(p: argparse.ArgumentParser) -> None:
    """`--package-path FOLDER` (repeatable), for the package:// meshes of a maker's URDF."""
    p.add_argument(
        "--package-path",
        action="append",
        default=[],
        metavar="FOLDER",
        help="folder holding the ROS packages of package:// meshes (repeatable; before ROS_PACKAGE_PATH)",
    )


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "hand", help="describe a hand (fingers, joints, sensing, pair features)", description=__doc__
    )
    p.add_argument("--urdf", default=None, help="hand URDF (default: the KineFuse hand)")
    p.add_argument("--sensing", default=None, help="sensing layout JSON (default: <urdf stem>.sensing.json)")
    p.add_argument("--palm", default=None, help="palm link when it is not the URDF root (default: the root)")
    add_package_path_argument(p)
    p.add_argument("--json", action="store_true", help="machine-readable description on stdout")
    return p


def run(args: argparse.Namespace) -> int:
    from kinefuse.hand import load_hand

    spec = load_hand(args.urdf, args.sensing, palm=args.palm, package_path=args.package_path or None)
    if args.json:
        json.dump(spec.to_dict(), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(format_hand(spec))
    return 0


def format_hand(spec) -> str:
    """Human-readable description of a HandSpec.

    Args:
        spec: a `kinefuse.hand.HandSpec`.

    Returns:
        Multi-line text.
    """
    lines = [
        f"hand {spec.name}: {spec.n_fingers} fingers, {spec.n_joints} joints, palm link {spec.palm_link!r}",
        f"  urdf:    {spec.urdf_path}",
        f"  sensing: {spec.sensing_path or 'inferred (contact on every tip, no F/T)'}",
    ]
    for f in spec.fingers:
        centre = ", ".join(f"{round(1000 * c, 1) + 0.0:.1f}" for c in f.tip_centre_m)  # no -0.0
        lines.append(
            f"  finger {f.name}: base {f.base_link}, tip {f.tip_link} (r = {f.tip_radius * 1000:.1f} mm at "
            f"({centre}) mm, contact {'yes' if f.contact else 'no'})"
        )
        for j in f.joints:
            k = spec.joint_names.index(j)
            marks = [m for m, on in (("F/T", spec.ft_mask[k]), ("contact", spec.contact_mask[k])) if on]
            limits = f"[{spec.lower[k]:+.3f}, {spec.upper[k]:+.3f}] rad"
            lines.append(f"    [{k:2d}] {j:<24} {limits}  {' '.join(marks)}".rstrip())
    lines.append("  finger-pair features (row finger i, column finger j):")
    names = spec.finger_names
    width = max(8, *(len(n) for n in names)) + 1
    for p, feature in enumerate(spec.pair_feature_names):
        lines.append(f"    {feature}")
        lines.append("      " + " " * width + "".join(f"{n:>{width}}" for n in names))
        for i, n in enumerate(names):
            row = "".join(f"{spec.pair_features[i, j, p]:>{width}.3f}" for j in range(len(names)))
            lines.append(f"      {n:<{width}}{row}")
    return "\n".join(lines) + "\n"
