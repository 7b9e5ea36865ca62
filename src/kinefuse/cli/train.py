"""`kinefuse train --encoder E --preset P --data DIR --out RUN [--seed S] [--steps N|--epochs N] [--resume]`.

Also runs under `torchrun --nproc_per_node N -m kinefuse.cli.main train ...` (DistributedDataParallel, one
process per GPU; every rank draws its own slice of each global batch).
"""

from __future__ import annotations

import argparse
import json
import sys


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from kinefuse.models.registry import encoder_names
    from kinefuse.train.trainer import STAGES

    p = sub.add_parser(
        "train", help="train one refiner (one stage of the two-stage schedule)", description=__doc__
    )
    p.add_argument("--encoder", required=True, help=", ".join(encoder_names()))
    p.add_argument("--preset", required=True, help="smoke, cpu or paper")
    p.add_argument("--data", required=True, help="dataset folder from `kinefuse generate`")
    p.add_argument("--out", required=True, help="run folder")
    p.add_argument("--seed", type=int, default=0)
    length = p.add_mutually_exclusive_group(required=True)
    length.add_argument("--steps", type=int, help="optimisation steps")
    length.add_argument("--epochs", type=float, help="epochs over the training split")
    p.add_argument(
        "--stage", default="auto", choices=STAGES, help="default: finetune with --init, else pretrain"
    )
    p.add_argument("--init", help="V-only pretrain run whose backbone and heads start stage 2")
    p.add_argument("--haptic-init", help="stage-1 (haptic) run whose encoder starts stage 2")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--workers", type=int, default=1, help="DataLoader processes rendering pairs (default 1)")
    p.add_argument("--val-every", type=int, default=200)
    p.add_argument("--ckpt-every", type=int, default=100)
    p.add_argument(
        "--frozen-epochs",
        type=float,
        default=3.0,
        help="stage 2: epochs with the visual backbone frozen (default 3)",
    )
    p.add_argument("--val-frames", type=int, default=64, help="held-out frames per validation (default 64)")
    p.add_argument(
        "--patience",
        type=int,
        default=0,
        help="stop after this many validations without a better val ADD (default 0: never)",
    )
    p.add_argument(
        "--occluded-share",
        type=float,
        default=1.0,
        help="share of pairs with synthetic occlusion (default 1: every pair, as the paper)",
    )
    p.add_argument(
        "--fine-share",
        type=float,
        default=0.0,
        help="share of pairs with second-iteration-sized hypothesis errors (0-3 deg, 0-3 mm; default 0)",
    )
    p.add_argument(
        "--hidden-share",
        type=float,
        default=0.0,
        help="share of pairs whose whole tool region is covered (the tool hidden; default 0)",
    )
    p.add_argument(
        "--focus",
        default="seg",
        choices=("seg", "none"),
        help="object focus: seg (a learned tool mask gates the observed crop; default) or none",
    )
    p.add_argument(
        "--gated",
        action="store_true",
        help="the gated dual-head refiner: a haptic-only head blended with the fused one by a learned gate",
    )
    p.add_argument(
        "--readout",
        default="mean",
        choices=("mean", "split"),
        help="how the heads pool the fused tokens: mean (one mean over visual and haptic tokens, the paper; "
        "default) or split (the haptic tokens through output weights of their own: docs/training.md)",
    )
    p.add_argument(
        "--haptic-features",
        default="raw",
        choices=("raw", "touch"),
        help="haptic input: raw (the paper's joint, contact and force channels; default) or touch (those and "
        "each fingertip against the tool's surface at the hypothesis: docs/training.md)",
    )
    p.add_argument("--no-bf16", action="store_true", help="train in fp32 even where bf16 is available")
    p.add_argument("--resume", action="store_true", help="continue the run in --out exactly where it stopped")
    p.add_argument("--json", action="store_true", help="print the training summary as JSON on stdout")
    return p


def _pair_config(args: argparse.Namespace):
    from kinefuse.errors import InputError
    from kinefuse.train.pairs import PairConfig

    for name in ("occluded_share", "fine_share", "hidden_share"):
        v = getattr(args, name)
        if not 0.0 <= v <= 1.0:  # also refuses NaN
            raise InputError(f"--{name.replace('_', '-')} {v}: must be in [0, 1]")
    return PairConfig(
        occluded_share=args.occluded_share, fine_share=args.fine_share, hidden_share=args.hidden_share
    )


def run(args: argparse.Namespace) -> int:
    from kinefuse.config import get_preset
    from kinefuse.errors import InputError
    from kinefuse.fileio import check_output_dir
    from kinefuse.train.trainer import TrainConfig, train

    get_preset(args.preset)
    check_output_dir(args.out)
    cfg = TrainConfig(
        encoder=args.encoder,
        preset=args.preset,
        data=args.data,
        out=args.out,
        seed=args.seed,
        stage=args.stage,
        steps=args.steps,
        epochs=args.epochs,
        init=args.init,
        haptic_init=args.haptic_init,
        batch_size=args.batch_size,
        lr=args.lr,
        workers=args.workers,
        val_every=args.val_every,
        ckpt_every=args.ckpt_every,
        bf16=False if args.no_bf16 else None,
        val_frames=args.val_frames,
        frozen_epochs=args.frozen_epochs,
        patience=args.patience,
        focus=args.focus,
        touch=args.haptic_features == "touch",
        gated=args.gated,
        readout=args.readout,
        pairs=_pair_config(args),
    )
    if args.resume:
        from kinefuse.models.checkpoint import load_config

        try:
            saved = TrainConfig.from_dict(load_config(args.out)["train"])
        except InputError:
            saved = None
        if saved is not None and saved != cfg:
            raise InputError(
                f"--resume: the arguments differ from the run in {args.out}; resume with the same ones"
            )
    summary = train(cfg, resume=args.resume)
    if args.json:
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        last = summary["last"]
        rate = summary["pairs_per_s_this_call"]
        msg = f"{summary['steps']} steps, {rate} pairs/s, loss {last.get('loss', 0):.4f}"
        if "val_add_cm" in last:
            msg += f", val ADD {last['val_add_cm']:.3f} cm"
        if summary.get("best_step") is not None:
            msg += (
                f"; model.safetensors holds the best validation: {summary['best_val_add_cm']:.3f} cm at step "
                f"{summary['best_step']}"
            )
        if summary.get("early_stopped"):
            msg += " (stopped early)"
        print(f"kinefuse train: {args.out}: {msg}", file=sys.stderr)
    return 0
