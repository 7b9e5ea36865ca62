"""`kinefuse` console script: parses arguments and dispatches to one module per subcommand.

Each subcommand module defines `add_parser(subparsers)` and `run(args) -> int`. Bad input raises
`kinefuse.errors.InputError`; it is printed as one line and the process exits with code 2. So is an operating
system error about a named file that the checks up front could not foresee (a folder made read-only during a
run, a full disk): `kinefuse CMD: error: PATH: Permission denied`.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import sys
import warnings
from contextlib import contextmanager

# OSErrors about a file that are the user's environment, not a bug: reported in one line with exit code 2
_USER_ERRNOS = frozenset(
    {
        errno.EACCES,
        errno.EPERM,
        errno.EROFS,
        errno.ENOSPC,
        errno.EDQUOT,
        errno.ENOENT,
        errno.ENOTDIR,
        errno.EISDIR,
        errno.EEXIST,
        errno.ENAMETOOLONG,
    }
)

# name -> module under kinefuse.cli; adding a subcommand is one module and one line here.
SUBCOMMANDS: dict[str, str] = {
    "hand": "kinefuse.cli.hand",
    "bench": "kinefuse.cli.bench",
    "generate": "kinefuse.cli.generate",
    "data": "kinefuse.cli.data",
    "train": "kinefuse.cli.train",
    "evaluate": "kinefuse.cli.evaluate",
    "experiment": "kinefuse.cli.experiment",
    "track": "kinefuse.cli.track",
    "demo": "kinefuse.cli.demo",
    "calibrate": "kinefuse.cli.calibrate",
    "measure": "kinefuse.cli.measure",
    "manip": "kinefuse.cli.manip",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="kinefuse", description="Visuo-haptic 6D pose tracking of tools held by multi-fingered hands."
    )
    from kinefuse import __version__

    parser.add_argument("--version", action="version", version=f"kinefuse {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in SUBCOMMANDS.values():
        mod = importlib.import_module(module)
        p = mod.add_parser(sub)
        p.set_defaults(_run=mod.run)
    return parser


@contextmanager
def _one_line_warnings(command: str):
    """Warnings shown as `kinefuse CMD: warning: MESSAGE`, one line (Python's default adds the source line
    that warned, which reads like a traceback)."""
    saved = warnings.formatwarning
    warnings.formatwarning = lambda message, *_args, **_kw: f"kinefuse {command}: warning: {message}\n"
    try:
        yield
    finally:
        warnings.formatwarning = saved


def main(argv: list[str] | None = None) -> int:
    from kinefuse.errors import InputError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with _one_line_warnings(args.command):
            return int(args._run(args) or 0)
    except InputError as exc:
        print(f"kinefuse {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        if exc.errno not in _USER_ERRNOS or not exc.filename:
            raise
        print(f"kinefuse {args.command}: error: {exc.filename}: {exc.strerror}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"kinefuse {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
