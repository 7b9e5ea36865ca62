"""`TrackerConfig`: the options of a `kinefuse.track.Tracker`, in one validated value.

    from kinefuse.track import Tracker, TrackerConfig

    tracker = Tracker.from_run("kinefuse-cpu", K=K, T_cam_palm=T_cam_palm)            # as shipped
    paper = Tracker.from_run("kinefuse-cpu", K=K, config=TrackerConfig(recovery=False, hand_motion=False))

The camera (K, image_hw), the hand-eye transform (T_cam_palm) and the calibration are the Tracker's own
arguments; everything that chooses how it tracks is here. A calibration stores the options it was fitted for
(tracking.json's "tracker" entry, written by `kinefuse calibrate`); a Tracker given no config takes those, and
the defaults below where the calibration has none (the shipped checkpoints' files predate the entry). Every
field is checked when the config is made: a bad value is a `TrackerInputError` naming the field.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields

import numpy as np

from kinefuse.track.inputs import TrackerInputError

RUNTIMES = ("onnx", "torch")


def _flag(name: str, value, allow_none: bool = False):
    if allow_none and value is None:
        return None
    if isinstance(value, bool | np.bool_):
        return bool(value)
    either = "True, False or None" if allow_none else "True or False"
    raise TrackerInputError(f"{name}: expected {either}, got {value!r}")


@dataclass(frozen=True)
class TrackerConfig:
    """How a `kinefuse.track.Tracker` tracks (module docstring).

    Attributes:
        iterations: refinement passes per frame, an integer >= 1; None = the calibration's (the passes its
            thresholds were fitted for: 1 for the shipped checkpoints, camera rate on a laptop CPU), or the
            paper's 2 for an uncalibrated checkpoint. Another count than the calibration's gets a
            CalibrationWarning: its score and status then use thresholds fitted for other features.
        bf16: bfloat16 autocast of the network (default False); None = where it measurably helps: on CUDA,
            and on CPUs with AMX/AVX512-BF16 for models of width >= 256 (paper preset: 2.2x; cpu preset: no
            gain, see docs/benchmarks.md).
        recovery: re-register a suspect update (`kinefuse.track.status.StatusJudge.suspect`, which includes
            one reported "lost"; default); False = open loop, as the paper's protocol.
        hand_motion: start each update's refinement from the estimate carried by the fingertips' rigid
            motion since the last update (`kinefuse.track.tracker.hand_motion`: the grasp holds the tool;
            needs T_cam_palm and haptic records; default); False = from the last estimate, as the paper's
            protocol.
        contact_step: where the update's crop sees little of the tool, hold the hand-carried estimate
            against the refinement and put the touching fingertips on the tool's surface
            (`kinefuse.track.contact`), both by `blind_weight` (1 when vision sees none of the tool, 0 from
            half of it on); needs T_cam_palm and haptic records; False (default) = the refinement alone.
        zero_modalities: haptic modalities zeroed at inference (the ablations of `kinefuse evaluate
            --zero-haptics`: names from `kinefuse.haptic_layout.MODALITIES`); default none.
        fold_batchnorm: run a copy with the CNN's BatchNorms folded into its convolutions (default: the same
            refinement with fewer operations; the floats differ in the last bits, which open-loop tracking
            can amplify); False runs an exact copy, as `kinefuse evaluate` does so that its numbers stay
            those of the unfolded network.
        runtime: what runs the network's encoders and heads: "onnx" (ONNX Runtime,
            `kinefuse.models.runtime`: the same function to float32 rounding; an update ~1.35x faster on a
            2-core AVX2 CPU), "torch", or None = "onnx" where it applies (the folded copy in float32 on the
            CPU, onnxruntime installed), else "torch". The choice is `Tracker.runtime`.
    """

    iterations: int | None = None
    bf16: bool | None = False
    recovery: bool = True
    hand_motion: bool = True
    contact_step: bool = False
    zero_modalities: tuple[str, ...] = ()
    fold_batchnorm: bool = True
    runtime: str | None = None

    def __post_init__(self) -> None:
        from kinefuse.haptic_layout import MODALITIES

        def put(name, value):
            object.__setattr__(self, name, value)

        if self.iterations is not None:
            from kinefuse.track.inputs import check_iterations

            put("iterations", check_iterations(self.iterations))
        put("bf16", _flag("bf16", self.bf16, allow_none=True))
        for name in ("recovery", "hand_motion", "contact_step", "fold_batchnorm"):
            put(name, _flag(name, getattr(self, name)))
        mods = self.zero_modalities
        mods = (mods,) if isinstance(mods, str) else mods
        try:
            mods = tuple(mods)
        except TypeError:
            raise TrackerInputError(f"zero_modalities: expected modality names, got {mods!r}") from None
        bad = [m for m in mods if not isinstance(m, str) or m not in MODALITIES]
        if bad:
            raise TrackerInputError(f"zero_modalities: unknown {bad} (choose from {', '.join(MODALITIES)})")
        put("zero_modalities", mods)
        if self.runtime is not None and (not isinstance(self.runtime, str) or self.runtime not in RUNTIMES):
            raise TrackerInputError(f"runtime: expected 'onnx', 'torch' or None, got {self.runtime!r}")

    def replace(self, **changes) -> TrackerConfig:
        """A copy with `changes` (checked as a new config)."""
        unknown = sorted(set(changes) - {f.name for f in fields(self)})
        if unknown:
            raise TrackerInputError(f"TrackerConfig: unknown option(s) {', '.join(unknown)}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """The fields as JSON values (tracking.json's "tracker" entry)."""
        d = dataclasses.asdict(self)
        d["zero_modalities"] = list(self.zero_modalities)
        return d

    @classmethod
    def from_dict(cls, d) -> TrackerConfig:
        """The config of a `to_dict` dict; fields it lacks take the defaults (a file written before them), a
        field it does not know is a TrackerInputError naming it."""
        if not isinstance(d, dict):
            raise TrackerInputError(f"tracker: expected an object of tracker options, got {d!r}")
        unknown = sorted(set(d) - {f.name for f in fields(cls)})
        if unknown:
            raise TrackerInputError(f"tracker: unknown option(s) {', '.join(unknown)}")
        return cls(**d)


def config_of(config, options: dict | None = None) -> TrackerConfig:
    """`config` (a TrackerConfig, a dict of its fields, or None = the defaults) with `options` (field
    values) put over it, checked."""
    if config is None:
        config = TrackerConfig()
    elif isinstance(config, dict):
        config = TrackerConfig.from_dict(config)
    elif not isinstance(config, TrackerConfig):
        raise TrackerInputError(f"config: expected a TrackerConfig, got {type(config).__name__}")
    return config.replace(**options) if options else config


__all__ = ["RUNTIMES", "TrackerConfig", "config_of"]
