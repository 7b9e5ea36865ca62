"""`kinefuse train`: one model, one stage of the paper's two-stage schedule (section III-E).

Stages:
- `pretrain`: the whole refiner from scratch (the V-only run that plays FoundationPose's pretrained role).
- `haptic`: stage 1, the haptic encoder with a haptic-only pose head that predicts the tool's pose in the
  palm frame from the haptic tensor alone (no rendering, fast).
- `finetune`: stage 2, the visual backbone and heads from a `pretrain` run (`--init`) and the haptic encoder
  from a `haptic` run (`--haptic-init`); the backbone is frozen for the first `frozen_epochs` epochs, then
  everything trains with the haptic branch at `haptic_lr_mult` (2.5x) the visual learning rate. V-only gets
  the identical schedule without a haptic branch.

Every stage writes a run folder (config.json, model.safetensors, train_state.pt, metrics.jsonl, TensorBoard
events in tb/, summary.json) and resumes exactly after a kill -9 with `--resume`.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from kinefuse.errors import InputError
from kinefuse.fileio import atomic_output
from kinefuse.geometry.se3 import perturb_pose
from kinefuse.models import checkpoint as mck
from kinefuse.models.precision import cpu_has_bf16
from kinefuse.train import checkpoint as ck
from kinefuse.train.haptic_stage import (
    HapticOnly,
    correction_loss,
    haptic_stage_loss,
    mean_palm_translation,
    validate_correction,
)
from kinefuse.train.losses import LossConfig, SurfaceSDF, ToolSDFs, batch_geometry, total_loss
from kinefuse.train.pairs import HAND_POINTS, PairConfig, PairDataset, collate
from kinefuse.train.schedule import ResumableBatchSampler, apply_schedule, param_groups

STAGES = ("auto", "pretrain", "haptic", "finetune")
METRICS_FILE = "metrics.jsonl"
LOADER_TIMEOUT_S = 300  # a rendering worker that delivers nothing for this long is an error, not a wait
SUMMARY_FILE = "summary.json"


@dataclass(frozen=True)
class TrainConfig:
    """One training run. Saved in the run folder's config.json.

    Attributes:
        encoder: a registered encoder (`kinefuse.models.registry`): "vonly", "naive", "finger_mlp", "joint16",
            "kinefuse" or one added with `register_encoder`.
        preset: model preset ("smoke", "cpu", "paper").
        data: dataset folder (kinefuse generate output).
        out: run folder.
        seed: seeds the model initialisation, sample order and every augmentation.
        stage: "pretrain", "haptic", "finetune" or "auto" (finetune when `init` is given, else pretrain).
        steps / epochs: length of the run (one of them; epochs over the training split).
        batch_size: pairs per step (per process under torchrun).
        lr: base (visual) learning rate of AdamW; weight_decay its decay.
        haptic_lr_mult: haptic-branch learning rate over the visual one (stage 2).
        frozen_epochs: stage-2 epochs with the visual backbone frozen.
        warmup_steps: linear learning-rate warm-up.
        init: run folder of a V-only `pretrain` run (backbone and heads for stage 2).
        haptic_init: run folder of a `haptic` run (haptic encoder and normaliser for stage 2).
        val_every, ckpt_every: steps between validations / checkpoints.
        val_frames: held-out frames in each validation (fixed hypotheses, identical for every model).
        workers: DataLoader worker processes rendering pairs (0 = in the training process).
        bf16: bfloat16 autocast (None = on where the hardware has it: CUDA, or a CPU with AMX/AVX512-BF16).
        grad_clip: gradient-norm clip.
        cache: read training images from a decompressed cache of the split (`kinefuse.train.cache`).
        threads: intra-op threads of the training process (None = the cores left over by the workers).
        focus: the refiner's object focus ("seg" or "none", `RefinerConfig.focus`).
        touch: the haptic encoder also reads the touch channels (`RefinerConfig.touch`: each fingertip
            against the tool's surface at the pair's hypothesis); False: the paper's raw channels only.
        gated: the gated dual-head refiner (`RefinerConfig.gated`: a haptic-only head blended with the fused
            one by a learned per-sample gate).
        readout: how the heads pool the fused tokens (`RefinerConfig.readout`: "mean" as the paper, or
            "split", the haptic tokens through output weights of their own).
        patience: stop early after this many validations in a row without a better validation ADD (0 =
            never). Either way model.safetensors holds the weights of the best validation (checkpoint
            selection), train_state.pt the latest ones.
    """

    encoder: str
    preset: str
    data: str
    out: str
    seed: int = 0
    stage: str = "auto"
    steps: int | None = None
    epochs: float | None = None
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-4
    haptic_lr_mult: float = 2.5
    frozen_epochs: float = 3.0
    warmup_steps: int = 50
    init: str | None = None
    haptic_init: str | None = None
    val_every: int = 200
    val_frames: int = 64
    ckpt_every: int = 100
    workers: int = 1
    bf16: bool | None = None
    grad_clip: float = 1.0
    cache: bool = True
    threads: int | None = None
    patience: int = 0
    focus: str = "seg"
    touch: bool = False
    gated: bool = False
    readout: str = "mean"
    loss: LossConfig = field(default_factory=LossConfig)
    pairs: PairConfig = field(default_factory=PairConfig)

    def __post_init__(self) -> None:
        if self.stage not in STAGES:
            raise InputError(f"--stage {self.stage!r}: choose from {', '.join(STAGES)}")
        if (self.steps is None) == (self.epochs is None):
            raise InputError("give exactly one of --steps and --epochs")
        if self.steps is not None and self.steps <= 0:
            raise InputError(f"--steps {self.steps}: must be > 0")
        if self.epochs is not None and not (math.isfinite(self.epochs) and self.epochs > 0):
            raise InputError(f"--epochs {self.epochs}: must be a finite number > 0")
        if self.batch_size <= 0 or self.workers < 0:
            raise InputError("--batch-size must be > 0, --workers >= 0")
        # `not x > 0` also refuses NaN (which would otherwise fail deep inside the first training step)
        for name, positive in (
            ("lr", True),
            ("haptic_lr_mult", True),
            ("grad_clip", True),
            ("weight_decay", False),
            ("frozen_epochs", False),
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and (v > 0 if positive else v >= 0)):
                flag = "--lr" if name == "lr" else name
                raise InputError(f"{flag} {v}: must be a finite number {'>' if positive else '>='} 0")
        if self.patience < 0:
            raise InputError(f"--patience {self.patience}: must be >= 0 (0 = no early stopping)")
        if self.resolved_stage == "finetune" and self.init is None:
            raise InputError("--stage finetune needs --init RUN (a V-only pretrain run)")
        if self.resolved_stage == "haptic" and self.encoder == "vonly":
            raise InputError("--stage haptic: the V-only model has no haptic encoder")
        if self.touch and self.encoder == "vonly":
            raise InputError("--haptic-features touch: V-only reads no haptics (it stays vision-only)")
        if self.gated and self.encoder == "vonly":
            raise InputError("--gated: V-only has no haptic head to gate")
        if self.readout != "mean" and self.encoder == "vonly":
            raise InputError(f"--readout {self.readout}: V-only has no haptic tokens to read out")
        if self.haptic_init is not None and self.encoder == "vonly":
            raise InputError("--haptic-init: the V-only model has no haptic encoder")

    @property
    def resolved_stage(self) -> str:
        if self.stage != "auto":
            return self.stage
        return "finetune" if self.init is not None else "pretrain"

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> TrainConfig:
        """Rebuild from `to_dict()` output (JSON turns tuples into lists)."""
        from kinefuse.data.augment import ForceAugment

        def tup(x: dict) -> dict:
            return {k: tuple(v) if isinstance(v, list) else v for k, v in x.items()}

        d = dict(d)
        pairs = tup(dict(d.pop("pairs", {})))
        if "force" in pairs:
            pairs["force"] = ForceAugment(**tup(pairs["force"]))
        loss = LossConfig(**d.pop("loss", {}))
        return TrainConfig(**d, loss=loss, pairs=PairConfig(**pairs))


# ---- helpers -----------------------------------------------------------------------------------------------
def _dist_info() -> tuple[int, int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0")), world


def _device(local_rank: int) -> torch.device:
    return torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")


def _tool_names(frames) -> list[str]:
    """The tools of a split's episodes, by name, sorted (the order of config.json's "tools")."""
    return sorted({e["object"] for e in frames.episodes})


def frame_tool_index(frames, names: list[str]) -> np.ndarray:
    """(len(frames),) int64: the index into `names` of each frame's tool (its episode's), in frame order."""
    pos = {n: i for i, n in enumerate(names)}
    return np.repeat(
        np.array([pos[e["object"]] for e in frames.episodes], dtype=np.int64),
        [int(e["frames"]) for e in frames.episodes],
    )


def _load_tools(data: str, names: list[str]) -> tuple[list, list]:
    """(records, Tools) of a dataset's tools `names`: the manifest's records (a bare name: older ones),
    each loaded once and checked against its recorded digest."""
    from kinefuse.data.io import dataset_tool_record
    from kinefuse.objects import tool_from_record

    records = [dataset_tool_record(data, n) for n in names]
    return records, [tool_from_record(r, f"{data}/manifest.json") for r in records]


def fit_normalizer(model: nn.Module, frames) -> None:
    """Fit the haptic normaliser on every frame of the training split (small arrays only, no images)."""
    from kinefuse.data.haptics import haptic_tensors
    from kinefuse.data.io import EpisodeReader

    tensors = []
    for e in frames.episodes:
        with EpisodeReader(e["path"]) as r:
            tensors.append(haptic_tensors(r.lowdim(), tau=frames.tau))
    model.normalizer.fit(torch.from_numpy(np.concatenate(tensors)))


def _append_metrics(run_dir: Path, row: dict) -> None:
    with open(run_dir / METRICS_FILE, "a") as f:
        f.write(json.dumps(row) + "\n")


def _trim_metrics(run_dir: Path, step: int) -> None:
    """After a resume, drop log rows written past the checkpoint (they will be written again)."""
    path = run_dir / METRICS_FILE
    if path.is_file():
        rows = [r for r in path.read_text().splitlines() if r and json.loads(r)["step"] <= step]
        with atomic_output(path) as tmp:
            Path(tmp).write_text("".join(r + "\n" for r in rows))


@torch.no_grad()
def validate(model, frames, tool, n_frames: int, bf16: bool, seed: int = 0, hand=None) -> dict:
    """Per-frame ADD (cm) and long-axis angle (deg) on `n_frames` held-out frames from fixed perturbed
    hypotheses: unrefined, after one and after two iterations. `tool`: the Tool of every frame, or a mapping
    from tool name to Tool (a split of several tools: each frame is refined and scored with its own).
    `hand`: the frames' HandSpec, needed by a model with touch channels."""
    from kinefuse.data.touch import touch_reader
    from kinefuse.geometry.metrics import add_cm, axis_error_deg

    tools = None if hasattr(tool, "model_points") else tool

    idx = np.unique(np.linspace(0, len(frames) - 1, min(n_frames, len(frames))).astype(int))
    touch = touch_reader(model.uses_haptics and model.cfg.touch, None, hand)
    g = torch.Generator().manual_seed(seed)
    errs = {0: [], 1: [], 2: []}
    axis = {0: [], 1: [], 2: []}
    for i in idx:
        fr = frames[int(i)]
        if tools is not None:
            tool = tools[fr["object"]]
        T_gt = fr["T_cam_obj"].to(torch.float64)
        T0 = perturb_pose(T_gt, (1.0, 10.0), (0.002, 0.010), g)
        poses = model.refine(
            fr["rgb"].numpy(),
            fr["depth"].numpy(),
            fr["K"].numpy().astype(np.float64),
            T0.numpy(),
            fr["haptics"].numpy() if model.uses_haptics else None,
            tool,
            iterations=2,
            autocast=bf16,
            touch=touch(fr, tool),
        )
        poses = poses + poses[-1:] * (2 - len(poses))  # a diverged first iteration stays where it was
        for k, T in enumerate([T0.numpy(), *poses]):
            errs[k].append(add_cm(T, T_gt.numpy(), tool.model_points))
            axis[k].append(axis_error_deg(T, T_gt.numpy(), tool.axis))
    return {
        "val_add_cm_unrefined": float(np.mean(errs[0])),
        "val_add_cm_it1": float(np.mean(errs[1])),
        "val_add_cm": float(np.mean(errs[2])),
        "val_axis_deg_unrefined": float(np.mean(axis[0])),
        "val_axis_deg": float(np.mean(axis[2])),
    }


def _load_init(model: nn.Module, cfg: TrainConfig) -> dict:
    """Stage 2: backbone and heads from the V-only run, haptic encoder and normaliser from the stage-1 run."""
    loaded = {}
    src = mck.read_weights(Path(cfg.init) / mck.MODEL_FILE)
    own = model.state_dict()
    take = {
        k: v
        for k, v in src.items()
        if k in own and own[k].shape == v.shape and not k.startswith(("haptic.", "normalizer."))
    }
    model.load_state_dict(take, strict=False)
    loaded["init"] = len(take)
    if cfg.haptic_init is not None:
        hs = mck.read_weights(Path(cfg.haptic_init) / mck.MODEL_FILE)
        # the encoder and normaliser; a gated touch model's haptic-only branch too (its stage-1 head)
        parts = ("haptic.", "normalizer.") + (
            ("haptic_head.", "haptic_out.") if model.cfg.gated and model.cfg.touch else ()
        )
        take = {k: v for k, v in hs.items() if k.startswith(parts)}
        missing = [k for k in own if k.startswith(parts) and k not in take]
        if missing:
            raise InputError(
                f"--haptic-init {cfg.haptic_init}: no weights for {missing[0]} (another encoder?)"
            )
        wrong = [k for k, v in take.items() if k in own and own[k].shape != v.shape]
        if wrong:
            raise InputError(
                f"--haptic-init {cfg.haptic_init}: {wrong[0]} has shape {tuple(take[wrong[0]].shape)}, this "
                f"model's {tuple(own[wrong[0]].shape)} (another haptic input: --haptic-features?)"
            )
        model.load_state_dict(take, strict=False)
        loaded["haptic_init"] = len(take)
    return loaded


def surface_samples(tool, n: int = 4000, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Evenly spread surface points (M,3, object frame, m) and their outward normals, for the losses (the
    samples of `kinefuse.objects.surface.ToolSurface`, which the touch channels query)."""
    from kinefuse.objects.surface import ToolSurface

    surface = ToolSurface(tool, n, seed)
    return torch.as_tensor(surface.points), torch.as_tensor(surface.normals)


# ---- the loop ----------------------------------------------------------------------------------------------
def train(
    cfg: TrainConfig, resume: bool = False, progress: bool = True, max_steps_this_call: int | None = None
) -> dict:
    """Run (or resume) one training stage; returns the summary that is also written to summary.json.

    Args:
        cfg: the run.
        resume: continue from the run folder's last checkpoint exactly (weights, optimizer, RNG, sample
            order); a run killed before its first checkpoint starts over.
        progress: show a progress bar on stderr.
        max_steps_this_call: stop after this many steps (tests use it to simulate an interruption).
    """
    from tqdm import tqdm

    from kinefuse.data.dataset import FrameDataset
    from kinefuse.data.io import dataset_hand

    rank, local_rank, world, device, bf16 = _runtime(cfg)
    stage = cfg.resolved_stage
    run_dir = Path(cfg.out)
    state = _resume_state(run_dir, resume)

    hand = dataset_hand(cfg.data)  # the hand the data was simulated with (our hand for older manifests)
    frames = FrameDataset(cfg.data, split="train")
    val_frames = FrameDataset(cfg.data, split="val")
    names, tool_recs, tools, tool, val_tool = _split_tools(cfg.data, frames, val_frames)
    model, module, loaded, (spe, total, frozen_until) = _build_model(cfg, stage, hand, frames, world, state)
    module.to(device)
    opt = torch.optim.AdamW(param_groups(module, cfg.lr, cfg.haptic_lr_mult, cfg.weight_decay))
    best = {"val_add_cm": None, "step": None, "bad": 0}  # checkpoint selection and early stopping
    step = _restore(state, module, opt, best, run_dir)
    config = _run_config(
        cfg, stage, model, hand, tools, bf16, world, loaded, run_dir, resumed=bool(state), tool_recs=tool_recs
    )
    if rank == 0:
        run_dir.mkdir(parents=True, exist_ok=True)
        ck.atomic_write_json(run_dir / mck.CONFIG_FILE, config)

    train_module = module
    if world > 1:
        train_module = nn.parallel.DistributedDataParallel(
            module, device_ids=[local_rank] if device.type == "cuda" else None
        )
    geom = _loss_geometry(tool, hand, device)
    frame_tool = None if len(tools) == 1 else frame_tool_index(frames, names)
    loader = _loader(cfg, stage, frames, tool, hand, model, step, rank, world, progress, frame_tool)
    writer = None
    if rank == 0:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(run_dir / "tb"), purge_step=step if step else None)

    t_start, wait_s, pairs_done = time.time(), 0.0, 0
    last: dict = {}
    early_stopped = bool(state and state.get("early_stopped"))  # a resumed run that had stopped early
    stop_at = total if max_steps_this_call is None else min(total, step + max_steps_this_call)
    bar = tqdm(
        total=total,
        initial=step,
        desc=f"train {cfg.encoder}/{stage}",
        disable=not progress or rank != 0,
        file=sys.stderr,
        dynamic_ncols=True,
    )
    after = _AfterStep(
        cfg=cfg, stage=stage, total=total, stop_at=stop_at, model=model, module=module, opt=opt, best=best,
        val_frames=val_frames, val_tool=val_tool, hand=hand, bf16=bool(bf16), run_dir=run_dir, config=config,
        writer=writer, bar=bar,
    )  # fmt: skip
    it = iter(loader)
    module.train()
    while step < stop_at and not early_stopped:
        t0 = time.time()
        batch = next(it)
        t_wait = time.time() - t0
        wait_s += t_wait
        batch = {k: v.to(device) for k, v in batch.items()}
        losses = _train_step(
            cfg, stage, model, module, train_module, opt, batch, geom, step, total, frozen_until, device, bf16
        )
        step += 1
        pairs_done += cfg.batch_size * world
        bar.update(1)
        row = _train_row(step, losses, opt, pairs_done / max(time.time() - t_start, 1e-9), t0, t_wait)
        bar.set_postfix(loss=f"{row['loss']:.4f}", pairs_s=f"{row['pairs_per_s']:.0f}")
        if rank == 0:
            early_stopped = _log_validate_save(after, step, row, early_stopped)
        last = row
        if world > 1 and cfg.patience:  # every process stops at the same step
            flag = torch.tensor([float(early_stopped)], device=device)
            torch.distributed.broadcast(flag, 0)
            early_stopped = bool(flag.item())
        if early_stopped:
            if rank == 0:
                msg = f"early stop at step {step}: {cfg.patience} validations without a better ADD"
                bar.write(msg, file=sys.stderr)
            break
    bar.close()
    if writer is not None:
        writer.close()
    summary = _summary(cfg, stage, step, total, spe, t_start, pairs_done, wait_s, last, best, early_stopped)
    if rank == 0:
        ck.atomic_write_json(run_dir / SUMMARY_FILE, summary)
    return summary


def _resume_state(run_dir: Path, resume: bool) -> dict | None:
    """The training state to resume from (`resume`; None: a run killed before its first checkpoint), after
    checking that `run_dir` holds a run to resume, or none to overwrite."""
    if resume and not any((run_dir / f).exists() for f in (mck.CONFIG_FILE, ck.POINTER_FILE, ck.STATE_FILE)):
        raise InputError(
            f"--resume: --out {run_dir} holds no run to resume (no {mck.CONFIG_FILE} or checkpoint); "
            "start it without --resume"
        )
    state = ck.load_train_state(run_dir) if resume else None
    if not resume and (run_dir / ck.POINTER_FILE).exists():
        raise InputError(f"--out {run_dir}: already holds a run; use --resume or another folder")
    return state


def _split_tools(data: str, frames, val_frames) -> tuple[list[str], list, list, object, object]:
    """The training tools (the manifest's records; a name: older manifests): one, or a family, each pair
    rendered and scored with its own episode's tool.

    Returns their names, records and Tools, the training pairs' tool (the Tool, or the list of a family's)
    and the validation's (the Tool, or a mapping from name to Tool when the splits hold several or others).
    """
    names = _tool_names(frames)
    tool_recs, tools = _load_tools(data, names)
    tool = tools[0] if len(tools) == 1 else tools
    val_tool = tool
    if len(tools) > 1 or _tool_names(val_frames) != names:
        val_names = [n for n in _tool_names(val_frames) if n not in names]
        val_tool = dict(zip(names, tools, strict=True))
        val_tool.update(zip(val_names, _load_tools(data, val_names)[1], strict=True))
    return names, tool_recs, tools, tool, val_tool


def _restore(state: dict | None, module: nn.Module, opt, best: dict, run_dir: Path) -> int:
    """Load a resumed run's weights, optimizer, RNG and checkpoint selection (into `best`), drop the metrics
    rows past its checkpoint; returns the step to continue from (0 for a fresh run)."""
    if state is None:
        return 0
    module.load_state_dict(state["model"])
    opt.load_state_dict(state["optimizer"])
    ck.set_rng_state(state["rng"])
    step = int(state["step"])
    best.update(state.get("best", {}))
    _trim_metrics(run_dir, step)
    return step


@dataclass
class _AfterStep:
    """What rank 0 needs after each training step (`_log_validate_save`): the run, the models, the optimizer,
    the checkpoint selection `best`, the validation split and its tool(s), the outputs."""

    cfg: TrainConfig
    stage: str
    total: int
    stop_at: int
    model: nn.Module
    module: nn.Module
    opt: torch.optim.Optimizer
    best: dict
    val_frames: object
    val_tool: object
    hand: object
    bf16: bool
    run_dir: Path
    config: dict
    writer: object
    bar: object


def _log_validate_save(run: _AfterStep, step: int, row: dict, early_stopped: bool) -> bool:
    """Rank 0 after training step `step`: log `row` to TensorBoard, validate when due (adding the scores to
    `row`, selecting the checkpoint), append `row` to metrics.jsonl, checkpoint when due. Returns whether to
    stop early (`early_stopped`: whether the run already had)."""
    cfg, stage = run.cfg, run.stage
    trained = run.module if stage == "haptic" else run.model  # what a haptic stage 1 saves: its module
    for k, v in row.items():
        if k != "step":
            run.writer.add_scalar(f"train/{k}", v, step)
    # a touch stage 1 (one tool) is scored on its correction
    scored = stage != "haptic" or (run.model.cfg.touch and hasattr(run.val_tool, "model_points"))
    if scored and (step % cfg.val_every == 0 or step == run.total):
        if stage == "haptic":
            row.update(
                validate_correction(run.module, run.val_frames, run.val_tool, run.hand, cfg.val_frames)
            )
        else:
            row.update(
                validate(run.model, run.val_frames, run.val_tool, cfg.val_frames, run.bf16, hand=run.hand)
            )
        run.module.train()
        _select(row, step, run.best, trained, run.run_dir, run.config, run.writer, run.bar)
        early_stopped = bool(cfg.patience) and run.best["bad"] >= cfg.patience
    _append_metrics(run.run_dir, row)
    if step % cfg.ckpt_every == 0 or step == run.stop_at or early_stopped:
        if run.best["val_add_cm"] is None:  # nothing validated yet: the latest weights
            ck.save_model(run.run_dir, trained, run.config)
        _save_state(run.run_dir, step, run.module, run.opt, run.best, early_stopped)
    return early_stopped


def _train_row(step: int, losses: dict, opt, pairs_per_s: float, t0: float, t_wait: float) -> dict:
    """The metrics.jsonl row of a training step: the losses, learning rate, throughput and timing."""
    row = {
        "step": step,
        **{k: float(v.detach()) for k, v in losses.items()},
        "lr": opt.param_groups[0]["lr"],
    }
    row["pairs_per_s"] = pairs_per_s
    row["step_s"], row["wait_s"] = time.time() - t0, t_wait
    return row


def _summary(
    cfg: TrainConfig,
    stage: str,
    step: int,
    total: int,
    spe: int,
    t_start: float,
    pairs_done: int,
    wait_s: float,
    last: dict,
    best: dict,
    early_stopped: bool,
) -> dict:
    """summary.json of this call: steps, throughput, the last row, the best validation, whether finished."""
    return {
        "encoder": cfg.encoder,
        "stage": stage,
        "steps": step,
        "total_steps": total,
        "steps_per_epoch": spe,
        "wall_s_this_call": round(time.time() - t_start, 2),
        "pairs_per_s_this_call": round(pairs_done / max(time.time() - t_start, 1e-9), 1),
        "data_wait_share": round(wait_s / max(time.time() - t_start, 1e-9), 3),
        "last": last,
        "best_val_add_cm": best["val_add_cm"],
        "best_step": best["step"],
        "early_stopped": early_stopped,
        "finished": step >= total or early_stopped,
    }


def _runtime(cfg: TrainConfig) -> tuple[int, int, int, torch.device, bool]:
    """Join the process group under torchrun, pick the device and CPU threads, decide bf16.

    Returns rank, local rank, world size, device and whether to autocast to bf16.
    """
    rank, local_rank, world = _dist_info()
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    device = _device(local_rank)
    if cfg.threads is not None:
        torch.set_num_threads(cfg.threads)
    elif device.type == "cpu" and cfg.workers > 0:
        # leave the rendering workers their cores: 144 vs 81 pairs/s, 1 worker on 2 cores (docs/benchmarks.md)
        torch.set_num_threads(max(1, (os.cpu_count() or 1) - cfg.workers))
    bf16 = cfg.bf16 if cfg.bf16 is not None else (torch.cuda.is_available() or cpu_has_bf16())
    return rank, local_rank, world, device, bf16


def _build_model(
    cfg: TrainConfig, stage: str, hand, frames, world: int, state: dict | None
) -> tuple[nn.Module, nn.Module, dict, tuple[int, int, int]]:
    """The refiner and the module this stage trains (the refiner, or its haptic part with the stage-1 head),
    initialised for a fresh run (normaliser fit, stage-2 weights, stage-1 offset), and the stage's length.

    Returns the refiner, the trained module, what was loaded into it (`_load_init`) and (steps per epoch,
    total steps, steps with a frozen backbone).
    """
    from kinefuse.models import make_model

    torch.manual_seed(cfg.seed)
    # V-only refuses both fields, so they are given only when on
    extra = {k: True for k in ("touch", "gated") if getattr(cfg, k)}
    if cfg.readout != "mean":
        extra["readout"] = cfg.readout
    model = make_model(cfg.encoder, cfg.preset, hand, seed=cfg.seed, focus=cfg.focus, **extra)
    module: nn.Module = HapticOnly(model) if stage == "haptic" else model

    spe = len(frames) // (cfg.batch_size * world)
    if spe == 0:
        raise InputError(
            f"--data {cfg.data}: {len(frames)} training frames, fewer than one batch of {cfg.batch_size}"
        )
    total = cfg.steps if cfg.steps is not None else max(1, math.ceil(cfg.epochs * spe))
    frozen_until = int(round(cfg.frozen_epochs * spe)) if stage == "finetune" else 0
    loaded: dict = {}
    if state is None:
        if model.normalizer is not None:
            fit_normalizer(model, frames)
        if stage == "finetune":
            loaded = _load_init(model, cfg)
        if stage == "haptic" and not model.cfg.touch:  # a touch head predicts the correction: no offset
            module.head.t_mean.copy_(mean_palm_translation(frames))
    return model, module, loaded, (spe, total, frozen_until)


def _hand_entry(data: str, hand) -> dict:
    """config.json's "hand": the dataset manifest's hand record (signature and source), or one made from the
    hand for a manifest without it; `Tracker.from_run` checks a hand against its signature."""
    from kinefuse.data.io import read_manifest
    from kinefuse.hand import hand_record

    record = read_manifest(data).get("hand")
    return record if isinstance(record, dict) else hand_record(hand)


def _run_config(
    cfg: TrainConfig,
    stage: str,
    model,
    hand,
    tools: list,
    bf16: bool,
    world: int,
    loaded: dict,
    run_dir: Path,
    resumed: bool,
    tool_recs: list | None = None,
) -> dict:
    """The run's config.json: the training and model configs, the hand, the training tools (every one's
    record, `kinefuse.objects.tool_record`, under "tools", in name order; the first one's name and record
    also under "tool" and "tool_record", as a run of one tool has always had them), data checksum, code
    revision; a resumed run keeps what its first call loaded."""
    from kinefuse.objects import tool_record

    recs = [
        rec if isinstance(rec, dict) else tool_record(t)
        for rec, t in zip(tool_recs or [None] * len(tools), tools, strict=True)
    ]
    return {
        "train": cfg.to_dict(),
        "stage": stage,
        "model": model.cfg.to_dict(),
        "hand": _hand_entry(cfg.data, hand),
        "tool": tools[0].name,
        "tool_record": recs[0],
        "tools": recs,
        "git_revision": ck.git_revision(),
        "data_manifest_sha256": ck.file_sha256(Path(cfg.data) / "manifest.json"),
        "bf16": bool(bf16),
        "world_size": world,
        "loaded": loaded
        or (json.loads((run_dir / mck.CONFIG_FILE).read_text()).get("loaded", {}) if resumed else {}),
    }


def _loss_geometry(tool, hand, device: torch.device) -> dict:
    """What the losses need of the tool and the hand: model points, fingertip radii, the surface SDF. `tool`:
    one Tool, or a list of them (pairs of several tools): model points T,N,3 (each tool's first N, the
    fewest any has) and a `ToolSDFs`, built once per run (`kinefuse.train.losses.batch_geometry`)."""
    if isinstance(tool, list):
        geoms = [_loss_geometry(t, hand, device) for t in tool]
        n = min(len(g["model_pts"]) for g in geoms)
        return {
            **geoms[0],
            "model_pts": torch.stack([g["model_pts"][:n] for g in geoms]),
            "sdf": ToolSDFs([g["sdf"] for g in geoms]),
        }
    surf_pts, surf_n = surface_samples(tool)
    geom = {
        "model_pts": torch.as_tensor(np.array(tool.model_points)),
        "tip_radius": torch.as_tensor([f.tip_radius for f in hand.fingers], dtype=torch.float64),
        "hand_pt_radius": torch.zeros(HAND_POINTS, dtype=torch.float64),  # points lie on the surface
    }
    geom = {k: v.to(device) for k, v in geom.items()}
    geom["sdf"] = SurfaceSDF(surf_pts.to(device), surf_n.to(device))
    return geom


def _loader(
    cfg: TrainConfig,
    stage: str,
    frames,
    tool,
    hand,
    model,
    step: int,
    rank: int,
    world: int,
    progress: bool,
    frame_tool: np.ndarray | None = None,
) -> torch.utils.data.DataLoader:
    """The training pairs in the resumable sample order from `step` on (no rendering in the haptic stage;
    frames from the small-array cache with `cfg.cache`). Several tools: `tool` a list, `frame_tool` each
    frame's index into it (`frame_tool_index`)."""
    pair_cfg = replace(cfg.pairs, render=stage != "haptic")
    source = frames
    if cfg.cache:  # the haptic stage needs no images, but reading them from HDF5 would cost ~20 ms a pair
        from kinefuse.train.cache import CachedFrames, build_cache

        source = CachedFrames(
            build_cache(frames, Path(cfg.data), "train", hand, progress=progress and rank == 0)
        )
    pairs = PairDataset(
        source,
        tool,
        hand,
        model.cfg.crop_px,
        model.cfg.crop_ratio,
        pair_cfg,
        frame_tool=frame_tool,
        touch=model.uses_haptics and model.cfg.touch,
    )
    sampler = ResumableBatchSampler(
        len(frames), cfg.batch_size, cfg.seed, start_step=step, rank=rank, world_size=world
    )
    return torch.utils.data.DataLoader(
        pairs,
        batch_sampler=sampler,
        num_workers=cfg.workers,
        collate_fn=collate,
        multiprocessing_context="spawn" if cfg.workers > 0 else None,
        persistent_workers=cfg.workers > 0,
        prefetch_factor=4 if cfg.workers > 0 else None,
        timeout=LOADER_TIMEOUT_S if cfg.workers > 0 else 0,
    )


def _train_step(
    cfg: TrainConfig,
    stage: str,
    model: nn.Module,
    module: nn.Module,
    train_module: nn.Module,
    opt: torch.optim.Optimizer,
    batch: dict,
    geom: dict,
    step: int,
    total: int,
    frozen_until: int,
    device: torch.device,
    bf16: bool,
) -> dict:
    """One optimizer step on one batch (learning-rate schedule, forward, loss, clipped backward); returns the
    losses."""
    apply_schedule(opt, model if stage != "haptic" else module, step, total, cfg.warmup_steps, frozen_until)
    with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bool(bf16)):
        if stage == "haptic" and model.cfg.touch:
            losses = correction_loss(
                train_module(batch["haptics"]), batch, batch_geometry(geom, batch)[0], cfg.loss.trans_norm_m
            )
        elif stage == "haptic":
            losses = haptic_stage_loss(
                train_module(batch["haptics"]),
                batch,
                batch_geometry(geom, batch)[0],
                module.head.t_mean,
                cfg.loss.trans_norm_m,
            )
        else:
            pred = train_module(batch["A"], batch["B"], batch.get("haptics"), batch["T_hyp"])
            losses = total_loss(pred, batch, geom, cfg.loss)
    opt.zero_grad(set_to_none=True)
    losses["loss"].backward()
    gnorm = torch.nn.utils.clip_grad_norm_(module.parameters(), cfg.grad_clip)
    if not torch.isfinite(gnorm):
        raise FloatingPointError(f"non-finite gradient at step {step}; lower --lr")
    opt.step()
    return losses


def _select(row: dict, step: int, best: dict, model, run_dir: Path, config: dict, writer, bar) -> None:
    """Log a validation, keep the best model (model.safetensors is the best validation ADD) and count the
    validations without improvement for early stopping (`best` is updated in place)."""
    for k in ("val_add_cm", "val_add_cm_it1"):
        writer.add_scalar(f"val/{k}", row[k], step)
    writer.add_scalar("val/val_axis_deg", row["val_axis_deg"], step)
    v1, v2 = row["val_add_cm_it1"], row["val_add_cm"]
    improved = best["val_add_cm"] is None or v2 < best["val_add_cm"]
    if improved:
        best.update(val_add_cm=v2, step=step, bad=0)
        ck.save_model(run_dir, model, config)
    else:
        best["bad"] += 1
    bar.write(
        f"step {step}: val ADD {v2:.3f} cm (after 1 iteration: {v1:.3f}; unrefined "
        f"{row['val_add_cm_unrefined']:.3f}), long axis {row['val_axis_deg']:.2f} deg"
        + (" *best*" if improved else f" (best {best['val_add_cm']:.3f} at {best['step']})"),
        file=sys.stderr,  # a log line: stdout is for the --json result
    )


def _save_state(run_dir: Path, step: int, module, opt, best: dict, early_stopped: bool) -> None:
    """The exact-resume checkpoint: weights, optimizer, RNG states, checkpoint selection, early stop."""
    ck.save_train_state(
        run_dir,
        step,
        {
            "step": step,
            "model": module.state_dict(),
            "optimizer": opt.state_dict(),
            "rng": ck.rng_state(),
            "best": dict(best),
            "early_stopped": early_stopped,
        },
    )
