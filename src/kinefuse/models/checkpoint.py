"""A trained refiner's files in its run folder, read back without unpickling anything: `load_run`.

The one place that loads checkpoints, for evaluation, the streaming tracker and stage-2 training alike;
`kinefuse.train.checkpoint` writes them (and the training state for exact resume).

- `config.json`: the model's `RefinerConfig` under "model", with the training configuration.
- `model.safetensors`: the weights, normaliser statistics included (they are buffers of the model).
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file

from kinefuse.errors import InputError

__all__ = ["CONFIG_FILE", "MODEL_FILE", "load_config", "load_run", "load_weights", "read_weights"]

MODEL_FILE = "model.safetensors"
CONFIG_FILE = "config.json"


def load_config(run_dir: Path) -> dict:
    """Read `config.json` of a run folder, with a clear error when it is missing or broken."""
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise InputError(f"{run_dir}: not a run folder (no {CONFIG_FILE})")
    try:
        config = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: broken JSON ({exc})") from None
    if not isinstance(config, dict):
        raise InputError(f"{path}: expected a JSON object, got {type(config).__name__}")
    return config


def read_weights(path: Path) -> dict[str, torch.Tensor]:
    """The tensors of a safetensors file; a garbage, truncated or empty file is an InputError naming it."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such weights file")
    try:
        return load_file(path)
    except (SafetensorError, OSError) as exc:
        raise InputError(f"{path}: not a readable safetensors file, corrupt or truncated ({exc})") from None


def load_weights(run_dir: Path, model: torch.nn.Module, strict: bool = True) -> None:
    """Load `model.safetensors` into `model` (safetensors: no code is unpickled)."""
    path = Path(run_dir) / MODEL_FILE
    if not path.is_file():
        raise InputError(f"{run_dir}: no {MODEL_FILE}")
    try:
        missing, unexpected = model.load_state_dict(read_weights(path), strict=strict)
    except RuntimeError as exc:  # missing, unexpected or mis-shaped tensors
        first = str(exc).strip().splitlines()
        why = " ".join(line.strip() for line in first[:2])[:200]
        raise InputError(f"{path}: weights do not match the model in config.json ({why})") from None
    if strict and (missing or unexpected):  # pragma: no cover - load_state_dict raises first when strict
        raise InputError(f"{path}: weights do not match the model")


def load_run(run_dir: str | Path):
    """Rebuild a trained refiner from its run folder (config.json, model.safetensors): (model, config)."""
    from kinefuse.models.config import RefinerConfig
    from kinefuse.models.factory import model_from_config

    config = load_config(run_dir)
    if "model" not in config:
        raise InputError(f"--run {run_dir}: config.json has no model section (a stage-1 haptic run?)")
    if config.get("stage") == "haptic":
        raise InputError(f"--run {run_dir}: a stage-1 (haptic-only) run cannot refine poses")
    model = model_from_config(RefinerConfig.from_dict(config["model"]))
    load_weights(run_dir, model)
    model.eval()
    return model, config
