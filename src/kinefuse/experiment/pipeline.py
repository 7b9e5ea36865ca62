"""`kinefuse experiment`: the paper's comparison in one command (section IV, Tables I and II).

generate -> V-only pretrain (one, shared: our stand-in for FoundationPose's pretrained weights) -> for every
seed and fused encoder a stage-1 haptic pretrain -> for every seed and model (V-only included) the identical
stage-2 fine-tune -> per-frame and sequential evaluation under graded synthetic occlusion, the physically
occluded episodes, haptic ablations, attention shares, qualitative strips -> DIR/report.md, report.json,
plots/*.png.

Every stage is cached in DIR (`kinefuse.experiment.stages`): running the command again skips what is done and
valid, and a training stage that was killed resumes from its last checkpoint.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from kinefuse.config import EXPERIMENT_PRESETS, ExperimentPreset
from kinefuse.errors import InputError
from kinefuse.experiment.stages import StageCache, machine_info
from kinefuse.models.registry import VONLY, encoder_names

# Inference-time haptic ablations: name -> modalities zeroed (the paper's structural-vs-informational test
# is "all"; the others keep one or two modalities).
ABLATIONS = {
    "full": (),
    "zero_all": ("all",),
    "proprio_only": ("ft", "contact"),
    "proprio_ft": ("contact",),
    "proprio_contact": ("ft",),
}


@dataclass
class Experiment:
    """One experiment folder and its plan."""

    preset: ExperimentPreset
    out: Path
    seeds: tuple[int, ...] = (0, 1, 2)
    encoders: tuple[str, ...] = field(default_factory=encoder_names)
    progress: bool = True
    manipulation: bool = False
    policy: str = "reorient-cpu"
    records: dict = field(default_factory=dict)
    stages: tuple[str, ...] | None = None  # glob patterns of the stages to run here (None: all)

    def __post_init__(self) -> None:
        known = encoder_names()
        bad = [e for e in self.encoders if e not in known]
        if bad:
            raise InputError(f"--encoders: unknown {', '.join(bad)} (choose from {', '.join(known)})")
        if VONLY not in self.encoders:
            self.encoders = (VONLY, *self.encoders)  # every comparison is against V-only
        if not self.seeds:
            raise InputError("--seeds: need at least one seed")
        self.out = Path(self.out)
        self.cache = StageCache(self.out, select=self.stages)

    # ---- stages ------------------------------------------------------------------------------------------
    def data_dir(self) -> Path:
        return self.out / "data" / "ds"

    def run_dir(self, name: str) -> Path:
        return self.out / name / "run"

    def _train(
        self, name: str, encoder: str, seed: int, stage: str, epochs: float, upstream: dict, **kw
    ) -> None:
        from kinefuse.train.pairs import PairConfig
        from kinefuse.train.trainer import TrainConfig, train

        p = self.preset
        run = self.run_dir(name)
        cfg = TrainConfig(
            encoder=encoder,
            preset=p.model_preset,
            data=str(self.data_dir()),
            out=str(run),
            seed=seed,
            stage=stage,
            epochs=epochs,
            batch_size=p.batch_size,
            workers=p.workers,
            val_every=p.val_every,
            frozen_epochs=p.frozen_epochs,
            pairs=PairConfig(**p.pairs),
            patience=p.patience,
            **kw,
        )
        inputs = {"train": cfg.to_dict(), "upstream": upstream}

        def work(d: Path) -> list[str]:
            train(cfg, resume=(run / "checkpoint.json").exists(), progress=self.progress)
            return ["run/model.safetensors", "run/summary.json"]

        self.records[name] = self.cache.run(name, inputs, work)

    def run(self) -> dict:
        from kinefuse.data.generate import generate

        p = self.preset
        t0 = time.time()
        data_inputs = {"data": p.data}
        self.records["data"] = self.cache.run(
            "data",
            data_inputs,
            lambda d: (
                generate(self.data_dir(), resume=self.data_dir().exists(), progress=self.progress, **p.data),
                ["ds/manifest.json"],
            )[1],
        )
        key = lambda name: self.records[name]["key"]  # noqa: E731
        self._train("vonly-pretrain", "vonly", 0, "pretrain", p.pretrain_epochs, {"data": key("data")})
        for seed in self.seeds:
            for enc in self.encoders:
                up = {"data": key("data"), "pretrain": key("vonly-pretrain")}
                extra = {}
                if enc != "vonly":
                    self._train(
                        f"{enc}-s{seed}-haptic", enc, seed, "haptic", p.haptic_epochs, {"data": key("data")}
                    )
                    up["haptic"] = key(f"{enc}-s{seed}-haptic")
                    extra["haptic_init"] = str(self.run_dir(f"{enc}-s{seed}-haptic"))
                self._train(
                    f"{enc}-s{seed}",
                    enc,
                    seed,
                    "finetune",
                    p.finetune_epochs,
                    up,
                    init=str(self.run_dir("vonly-pretrain")),
                    **extra,
                )
        for seed in self.seeds:
            for enc in self.encoders:
                self._evaluate(enc, seed)
            if "kinefuse" in self.encoders:
                self._ablate("kinefuse", seed)
        self._attention()
        self._qualitative()
        if self.manipulation:
            self._manipulation()
        unmatched = self.cache.unmatched()
        if unmatched:  # what was selected ran; a pattern that names no stage is a mistake worth saying
            raise InputError(
                f"--stages {','.join(unmatched)}: matches none of this experiment's stages "
                f"({', '.join(self.cache.names[:6])}, ...)"
            )
        left = [n for n, r in self.records.items() if isinstance(r, dict) and r.get("skipped")]
        if left:  # another process (--stages) owns them: the report waits for a run that finds all done
            return {"left": left, "wall_s_total_this_call": round(time.time() - t0, 1)}
        from kinefuse.experiment.report import write_report

        report = write_report(self)
        report["wall_s_total_this_call"] = round(time.time() - t0, 1)
        return report

    def _eval_stage(self, name: str, upstream: str | None, inputs: dict, fn) -> None:
        """A stage whose work is `fn() -> dict`, written to result.json; keyed on `inputs` and the upstream
        stage's key (None: no upstream stage)."""
        if upstream is not None:
            inputs = {"upstream": self.records[upstream]["key"], **inputs}

        def work(d: Path) -> list[str]:
            from kinefuse.fileio import atomic_write_json

            atomic_write_json(d / "result.json", fn())
            return ["result.json"]

        self.records[name] = self.cache.run(name, inputs, work)

    def result(self, name: str) -> dict:
        return json.loads((self.out / name / "result.json").read_text())

    def _load(self, name: str):
        from kinefuse.data.dataset import FrameDataset
        from kinefuse.models.checkpoint import load_run
        from kinefuse.objects import config_tool

        model, config = load_run(self.run_dir(name))
        return model, config_tool(config), FrameDataset(self.data_dir(), split="test")

    def _evaluate(self, enc: str, seed: int) -> None:
        from kinefuse.eval.evaluate import perframe, sequential

        p = self.preset

        def fn() -> dict:
            model, tool, test = self._load(f"{enc}-s{seed}")
            clean = [e for e in test.episodes if not e.get("occluded", False)]
            phys = [e for e in test.episodes if e.get("occluded", False)]
            if not clean and not phys:
                raise InputError("no test episodes")
            return {
                "perframe": perframe(model, test, tool, p.ratios, p.perframe_frames, progress=self.progress),
                "sequential": sequential(
                    model, clean or phys, tool, p.ratios, progress=self.progress, max_frames=p.seq_max_frames
                ),
                "physical": sequential(
                    model, phys, tool, (0.0,), progress=self.progress, max_frames=p.seq_max_frames
                )
                if phys
                else None,
            }

        self._eval_stage(f"eval-{enc}-s{seed}", f"{enc}-s{seed}", {"ratios": p.ratios}, fn)

    def _ablate(self, enc: str, seed: int) -> None:
        from kinefuse.eval.evaluate import sequential

        p = self.preset

        def fn() -> dict:
            model, tool, test = self._load(f"{enc}-s{seed}")
            eps = [e for e in test.episodes if not e.get("occluded", False)] or test.episodes
            return {
                name: sequential(
                    model,
                    eps,
                    tool,
                    p.ablation_ratios,
                    zero,
                    progress=self.progress,
                    max_frames=p.seq_max_frames,
                )
                for name, zero in ABLATIONS.items()
            }

        self._eval_stage(
            f"ablation-{enc}-s{seed}",
            f"{enc}-s{seed}",
            {"ratios": p.ablation_ratios, "ablations": ABLATIONS},
            fn,
        )

    def _attention(self) -> None:
        p = self.preset
        fused = [e for e in self.encoders if e != "vonly"]
        for enc in fused:
            for seed in self.seeds:
                self._eval_stage(
                    f"attention-{enc}-s{seed}",
                    f"{enc}-s{seed}",
                    {"ratios": p.ratios},
                    lambda enc=enc, seed=seed: attention_by_occlusion(
                        *self._load(f"{enc}-s{seed}"), p.ratios, p.perframe_frames
                    ),
                )

    def _qualitative(self) -> None:
        from kinefuse.eval.qualitative import qualitative_strips

        if "kinefuse" not in self.encoders:
            return
        p = self.preset
        seed = self.seeds[0]
        inputs = {
            "upstream": [self.records[f"{e}-s{seed}"]["key"] for e in ("vonly", "kinefuse")],
            "steps": p.qualitative_steps,
        }

        def work(d: Path) -> list[str]:
            qualitative_strips(
                {e: self.run_dir(f"{e}-s{seed}") for e in ("vonly", "kinefuse")},
                self.data_dir(),
                d / "strips.png",
                ratio=0.3,
                steps=p.qualitative_steps,
            )
            return ["strips.png"]

        self.records["qualitative"] = self.cache.run("qualitative", inputs, work)

    def manip_encoders(self) -> list[str]:
        wanted = self.preset.manip_encoders
        return [e for e in self.encoders if wanted is None or e in wanted]

    def _manipulation(self) -> None:
        """Table II: the fixed policy driven by ground truth and by each model's tracker; tolerance grid."""
        from kinefuse.control.evaluate import evaluate_source, tolerance_grid
        from kinefuse.control.policy import load_policy, resolve_policy
        from kinefuse.fileio import file_sha256

        p = self.preset
        policy, meta = load_policy(self.policy)
        pkey = {"policy_steps": meta["steps"], "policy_net": meta["net_arch"], "policy_obs": meta["obs_dim"]}
        pkey["policy_sha256"] = file_sha256(resolve_policy(self.policy) / "policy.safetensors")
        base = {**pkey, "episodes": p.manip_episodes, "max_steps": p.manip_max_steps}
        image = (p.data.get("width", 640), p.data.get("height", 480))

        self._eval_stage(
            "manip-gt",
            None,
            {**base, "seeds": list(self.seeds)},
            lambda: evaluate_source(
                policy, "gt", 0.0, p.manip_episodes, list(self.seeds), p.manip_max_steps, image, self.progress
            ),
        )
        for enc in self.manip_encoders():
            for seed in self.seeds:
                run = self.run_dir(f"{enc}-s{seed}")
                self._eval_stage(
                    f"manip-{enc}-s{seed}",
                    f"{enc}-s{seed}",
                    {**base, "ratios": p.ratios},
                    lambda run=run, seed=seed: {
                        str(r): evaluate_source(
                            policy,
                            f"tracker-open:{run}",  # open loop, as Table I and the paper's protocol
                            r,
                            p.manip_episodes,
                            [seed],
                            p.manip_max_steps,
                            image,
                            self.progress,
                        )
                        for r in p.ratios
                    },
                )
        cms, degs, n_ep = p.manip_tolerance
        self._eval_stage(
            "manip-tolerance",
            None,
            {**pkey, "grid": [list(cms), list(degs), n_ep], "max_steps": p.manip_max_steps},
            lambda: tolerance_grid(policy, cms, degs, n_ep, 1, p.manip_max_steps, self.progress),
        )


@torch.no_grad()
def attention_by_occlusion(model, tool, frames, ratios, n_frames: int, hand=None) -> dict:
    """Mean share of attention on visual vs haptic tokens per head of the translation and rotation heads.

    Returns {ratio: {"trans": H x [visual, haptic], "rot": ...}} averaged over up to `n_frames` test frames,
    refined from the same seeded hypotheses and occlusion masks as the per-frame evaluation. A model with
    touch channels reads them at each hypothesis; it needs the frames' `hand` (default: our hand).
    """
    from kinefuse.data.augment import EVAL_SEED, eval_occlusion_rng, occlude_frame
    from kinefuse.data.touch import touch_reader
    from kinefuse.geometry.se3 import perturb_pose
    from kinefuse.models import make_crops

    if model.cfg.touch and hand is None:
        from kinefuse.hand import load_hand

        hand = load_hand()
    touch = touch_reader(model.uses_haptics and model.cfg.touch, tool, hand)

    idx = np.unique(np.linspace(0, len(frames) - 1, min(n_frames, len(frames))).astype(int))
    out = {}
    for ratio in ratios:
        g = torch.Generator().manual_seed(EVAL_SEED)
        acc = {"trans": [], "rot": []}
        for i in idx:
            fr = {k: v.numpy() if isinstance(v, torch.Tensor) else v for k, v in frames[int(i)].items()}
            T0 = perturb_pose(
                torch.as_tensor(fr["T_cam_obj"], dtype=torch.float64), (1.0, 10.0), (0.002, 0.01), g
            )
            rng = eval_occlusion_rng(EVAL_SEED, int(fr["episode_index"]), int(fr["frame"]), ratio)
            rgb, depth, _ = occlude_frame(fr["rgb"], fr["depth"], fr["mask"], ratio, rng)
            A, B, _ = make_crops(
                rgb,
                depth,
                fr["K"].astype(np.float64),
                T0[None],
                tool,
                model.cfg.crop_px,
                crop_ratio=model.cfg.crop_ratio,
            )
            h = torch.as_tensor(fr["haptics"])[None]
            if model.cfg.touch:
                h = model.with_touch(h, T0[None], touch(fr))
            o = model(A, B, h, T0[None].float(), return_attention=True)
            for k in acc:
                acc[k].append(o["attn"][k][0].numpy())
        out[f"{ratio:.1f}"] = {k: np.mean(v, axis=0).round(4).tolist() for k, v in acc.items()}
    return out


def run_experiment(
    preset: str,
    out: str | Path,
    seeds: int = 3,
    encoders=None,
    progress: bool = True,
    manipulation: bool = False,
    policy: str = "reorient-cpu",
    stages: tuple[str, ...] | None = None,
) -> dict:
    """Run (or continue) an experiment; returns the report dictionary also written to report.json.

    `encoders`: registered encoder names (`kinefuse.models.registry`; None = all of them); V-only is always
    included. `stages`: glob patterns of the stage names this call may run (None: all), so several processes
    or machines sharing DIR can split the work; stages outside them that are not done yet are left, and the
    report is written only by a call that finds every stage done (then it returns {"left": [names], ...}).
    """
    if preset not in EXPERIMENT_PRESETS:
        raise InputError(f"--preset {preset!r}: choose from {', '.join(EXPERIMENT_PRESETS)}")
    if seeds < 1:
        raise InputError(f"--seeds {seeds}: need at least 1")
    exp = Experiment(
        EXPERIMENT_PRESETS[preset],
        Path(out),
        tuple(range(seeds)),
        encoder_names() if encoders is None else tuple(encoders),
        progress,
        manipulation,
        policy,
        stages=stages,
    )
    exp.records["machine"] = machine_info()
    return exp.run()
