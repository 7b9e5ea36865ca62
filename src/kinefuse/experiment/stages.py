"""A stage cache for long experiments: each stage runs once, is skipped when done and valid, and records the
command, the machine and its wall time.

A stage is done when `DIR/<name>/stage.json` exists, its key (a hash of the stage's inputs: configuration,
code version of the inputs it depends on, upstream stage keys) matches, and every output it listed exists.
The stage function itself should be resumable (training resumes from its checkpoint), so a killed run loses
at most the work since the last checkpoint.
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
import os
import platform
import shlex
import sys
import time
from collections.abc import Callable
from pathlib import Path

from kinefuse.fileio import atomic_write_json

STAGE_FILE = "stage.json"


def stage_key(inputs: dict) -> str:
    """A stable hash of a JSON-able description of a stage's inputs."""
    return hashlib.sha256(json.dumps(inputs, sort_keys=True, default=str).encode()).hexdigest()[:16]


def machine_info() -> dict:
    """What ran the stage: CPU model, cores, Python, torch and the accelerator if any."""
    import torch

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
    }


class StageCache:
    """Runs named stages under one root folder, skipping those already done with the same inputs."""

    def __init__(
        self, root: Path, log: Callable[[str], None] | None = None, select: tuple[str, ...] | None = None
    ) -> None:
        """`select`: glob patterns of the stages this process may run (None: all); a stage that matches none
        and is not done is left for another process sharing the folder (its record says "skipped")."""
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.log = log or (lambda msg: print(msg, file=sys.stderr))
        self.select = select
        self.names: list[str] = []  # every stage asked for, in order

    def unmatched(self) -> list[str]:
        """The `select` patterns that matched none of the stages asked for so far (a typo such as 'evl-*')."""
        return [p for p in self.select or () if not any(fnmatch.fnmatchcase(n, p) for n in self.names)]

    def record(self, name: str) -> dict | None:
        path = self.root / name / STAGE_FILE
        if not path.is_file():
            return None
        try:
            return json.loads(path.read_text())
        except json.JSONDecodeError:
            return None

    def is_done(self, name: str, inputs: dict) -> bool:
        rec = self.record(name)
        if rec is None or rec.get("key") != stage_key(inputs):
            return False
        return all((self.root / name / out).exists() for out in rec.get("outputs", []))

    def run(self, name: str, inputs: dict, fn: Callable[[Path], list[str]]) -> dict:
        """Run `fn(stage_dir) -> outputs` unless the stage is done with these inputs; return its record."""
        self.names.append(name)
        if self.is_done(name, inputs):
            self.log(f"[stage] {name}: done, skipped")
            return self.record(name)
        if self.select is not None and not any(fnmatch.fnmatchcase(name, pat) for pat in self.select):
            self.log(f"[stage] {name}: not selected (--stages), left to another run")
            return {"name": name, "key": stage_key(inputs), "skipped": True}
        stage_dir = self.root / name
        stage_dir.mkdir(parents=True, exist_ok=True)
        (stage_dir / STAGE_FILE).unlink(missing_ok=True)  # inputs changed or incomplete: redo
        self.log(f"[stage] {name}: running")
        t0 = time.time()
        outputs = fn(stage_dir)
        rec = {
            "name": name,
            "key": stage_key(inputs),
            "inputs": inputs,
            "outputs": list(outputs),
            "wall_s": round(time.time() - t0, 2),
            "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "command": " ".join(shlex.quote(a) for a in sys.argv),
            "machine": machine_info(),
        }
        atomic_write_json(stage_dir / STAGE_FILE, rec)
        self.log(f"[stage] {name}: finished in {rec['wall_s']:.1f} s")
        return rec
