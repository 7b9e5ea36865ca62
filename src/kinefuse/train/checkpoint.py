"""Run-folder files of training, written atomically; `kinefuse.models.checkpoint` reads a trained model back.

A run folder holds (docs/architecture.md, "Files"):

- `config.json`: the model and training configuration, git revision, data manifest hash.
- `model.safetensors`: the weights, normaliser statistics included (they are buffers of the model).
- `train_state.pt`: weights, optimizer, scheduler and RNG states for exact resume, in one file; plain tensors
  and containers only, read back with `torch.load(weights_only=True)`.
- `checkpoint.json`: written last; names the step of `train_state.pt`. A kill -9 at any moment leaves either
  the previous complete checkpoint or the new one, never a mix.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import torch
from safetensors.torch import save_file

from kinefuse.errors import InputError
from kinefuse.fileio import atomic_output, atomic_write_json, file_sha256
from kinefuse.models.checkpoint import CONFIG_FILE, MODEL_FILE

__all__ = ["atomic_write_json", "file_sha256", "git_revision", "save_model", "save_weights"]

STATE_FILE = "train_state.pt"
POINTER_FILE = "checkpoint.json"


def git_revision() -> str:
    """The git commit of the source tree (with '-dirty' when it has changes), or 'unknown'."""
    root = Path(__file__).resolve().parents[3]
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5
        )
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(
            ["git", "status", "--porcelain"], cwd=root, capture_output=True, text=True, timeout=5
        )
        return rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def save_weights(path: Path, module: torch.nn.Module) -> None:
    """Write `module`'s state dict to `path` as safetensors (CPU tensors), atomically."""
    state = {k: v.detach().contiguous().cpu() for k, v in module.state_dict().items()}
    with atomic_output(path) as tmp:
        save_file(state, tmp)


def save_model(run_dir: Path, model: torch.nn.Module, config: dict) -> None:
    """Write `model.safetensors` and `config.json` (atomically, weights first)."""
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    save_weights(Path(run_dir) / MODEL_FILE, model)
    atomic_write_json(Path(run_dir) / CONFIG_FILE, config)


def rng_state() -> dict:
    """The global torch RNG state (dropout, initialisation). Everything else draws from explicit generators
    seeded by (seed, step), so it needs no saved state."""
    return {"torch": torch.get_rng_state()}


def set_rng_state(state: dict) -> None:
    """Restore what `rng_state` returned."""
    torch.set_rng_state(state["torch"])


def save_train_state(run_dir: Path, step: int, state: dict) -> None:
    """Write `train_state.pt` (tensors and containers only), then the pointer naming `step`."""
    with atomic_output(Path(run_dir) / STATE_FILE) as tmp:
        torch.save(state, tmp)
    atomic_write_json(Path(run_dir) / POINTER_FILE, {"step": int(step), "files": [MODEL_FILE, STATE_FILE]})


def load_train_state(run_dir: Path) -> dict | None:
    """Read `train_state.pt` with `weights_only=True`; None when the run has no complete checkpoint yet.

    Raises:
        InputError: a corrupt, truncated or foreign `train_state.pt` or `checkpoint.json`, naming the file.
    """
    run_dir = Path(run_dir)
    if not (run_dir / POINTER_FILE).is_file() or not (run_dir / STATE_FILE).is_file():
        return None
    path = run_dir / STATE_FILE
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a damaged pickle can fail in any way (IndexError, ValueError, ...)
        why = str(exc).strip().splitlines()[0][:160] if str(exc).strip() else type(exc).__name__
        raise InputError(
            f"{path}: corrupt or truncated training state ({why}); delete it to start over"
        ) from None
    if not isinstance(state, dict) or "step" not in state:
        raise InputError(f"{path}: not a kinefuse training state (no step)")
    try:
        pointer = json.loads((run_dir / POINTER_FILE).read_text())
        pointer_step = int(pointer["step"])
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{run_dir / POINTER_FILE}: corrupt checkpoint pointer ({exc})") from None
    if int(state.get("step", -1)) != pointer_step:
        raise InputError(
            f"{run_dir}: {STATE_FILE} is at step {state.get('step')}, pointer says {pointer['step']}"
        )
    return state
