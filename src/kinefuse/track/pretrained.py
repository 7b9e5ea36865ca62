"""Checkpoints shipped with the package: cpu-preset models trained by `kinefuse train` on our generated data.

    from kinefuse.track import Tracker, pretrained
    tracker = Tracker.from_run(pretrained("kinefuse-cpu"), K=K)

Each is a run folder (config.json, model.safetensors, summary.json) under `kinefuse/track/checkpoints/`.
"""

from __future__ import annotations

from pathlib import Path

from kinefuse.errors import InputError

CHECKPOINTS = Path(__file__).resolve().parent / "checkpoints"


def available() -> list[str]:
    """Names of the shipped checkpoints."""
    if not CHECKPOINTS.is_dir():
        return []
    return sorted(p.name for p in CHECKPOINTS.iterdir() if (p / "model.safetensors").is_file())


def pretrained(name: str) -> Path:
    """The run folder of a shipped checkpoint, or a run folder path given as is."""
    if (CHECKPOINTS / name / "model.safetensors").is_file():
        return CHECKPOINTS / name
    if Path(name).is_dir():
        return Path(name)
    known = ", ".join(available()) or "none shipped yet"
    raise InputError(f"checkpoint {name!r}: neither a shipped checkpoint ({known}) nor a run folder")
