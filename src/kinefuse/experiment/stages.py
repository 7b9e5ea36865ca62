"""A stage cache for long experiments: each stage runs once, is skipped when done and valid, and records the
command, the machine and its wall time.

A stage is done when `DIR/<name>/stage.json` exists, its key (a hash of the stage's inputs: configuration,
code version of the inputs it depends on, upstream stage keys) matches, and every output it listed exists.
The stage function itself should be resumable (training resumes from its checkpoint), so a killed run loses
at most the work since the last checkpoint.

Wall time adds up across resumes: while a stage runs, a heartbeat thread rewrites `DIR/<name>/calls.json`
every `HEARTBEAT_S` seconds with each call's time so far (and the stage key), so a call that is killed leaves
its time behind; the call that finishes the stage adds it up. The record's `wall_s` is the sum over every
call with the same key (a changed key starts the count again), `calls_s` the calls one by one and
`wall_s_this_call` the last.
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
import os
import platform
import shlex
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from kinefuse.fileio import atomic_write_json

STAGE_FILE = "stage.json"
CALLS_FILE = "calls.json"  # the time of each call so far, rewritten by the heartbeat (module docstring)
HEARTBEAT_S = 10.0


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
        key = stage_key(inputs)
        with _CallClock(stage_dir / CALLS_FILE, key) as clock:
            outputs = fn(stage_dir)
        calls = clock.calls()
        rec = {
            "name": name,
            "key": key,
            "inputs": inputs,
            "outputs": list(outputs),
            "wall_s": round(sum(calls), 2),
            "wall_s_this_call": round(calls[-1], 2),
            "calls_s": [round(c, 2) for c in calls],
            "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "command": " ".join(shlex.quote(a) for a in sys.argv),
            "machine": machine_info(),
        }
        atomic_write_json(stage_dir / STAGE_FILE, rec)
        (stage_dir / CALLS_FILE).unlink(missing_ok=True)
        done = f"finished in {rec['wall_s']:.1f} s"
        if len(calls) > 1:
            done += f" over {len(calls)} calls ({rec['wall_s_this_call']:.1f} s in this one)"
        self.log(f"[stage] {name}: {done}")
        return rec


class _CallClock:
    """Times one call of a stage and keeps the times of the earlier calls with the same key in `path`,
    rewritten every HEARTBEAT_S s by a daemon thread (so a killed call's time survives to within that)."""

    def __init__(self, path: Path, key: str) -> None:
        self.path, self.key = path, key
        self.earlier = self._earlier()
        self.t0 = time.monotonic()
        self._end: float | None = None  # set when the call ends: its time no longer grows
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True)

    def _earlier(self) -> list[float]:
        try:
            saved = json.loads(self.path.read_text())
        except (OSError, json.JSONDecodeError):
            return []
        if not isinstance(saved, dict) or saved.get("key") != self.key:
            return []  # other inputs: their time is not this stage's
        calls = saved.get("calls_s")
        ok = isinstance(calls, list) and all(isinstance(c, int | float) and c >= 0 for c in calls)
        return [float(c) for c in calls] if ok else []

    def calls(self) -> list[float]:
        end = time.monotonic() if self._end is None else self._end
        return [*self.earlier, end - self.t0]

    def _write(self) -> None:
        try:
            atomic_write_json(self.path, {"key": self.key, "calls_s": [round(c, 2) for c in self.calls()]})
        except OSError:  # a full disk must not fail the stage for its bookkeeping
            pass

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_S):
            self._write()

    def __enter__(self) -> _CallClock:
        self._write()
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._end = time.monotonic()
        self._stop.set()
        self._thread.join()
        self._write()
