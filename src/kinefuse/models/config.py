"""`RefinerConfig`: everything needed to rebuild a refiner, serialisable to JSON (a checkpoint's config.json).

The hand enters only through its sizes, its finger-major joint layout and its finger-pair features, so a
checkpoint can be rebuilt without the URDF; `RefinerConfig.from_preset(encoder, preset, hand_spec)` fills
them from a `kinefuse.hand.HandSpec`.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from kinefuse.config import get_preset
from kinefuse.errors import InputError
from kinefuse.haptic_layout import CHANNELS as HAPTIC_CHANNELS
from kinefuse.haptic_layout import MODALITIES, N_TOUCH
from kinefuse.haptic_layout import TAU as TAU_DEFAULT

__all__ = ["RefinerConfig", "HAPTIC_CHANNELS", "TAU_DEFAULT", "FOCUS_MODES"]

FOCUS_MODES = ("none", "seg")
READOUTS = ("mean", "split")  # RefinerConfig.readout


def _int_tuple(value, name: str) -> tuple[int, ...]:
    arr = np.asarray(value)
    if arr.ndim != 1 or (arr.size and not np.issubdtype(arr.dtype, np.integer)):
        raise InputError(f"RefinerConfig.{name}: expected a 1-D sequence of ints, got {value!r}")
    return tuple(int(v) for v in arr)


@dataclass(frozen=True)
class RefinerConfig:
    """Refiner architecture (the paper, section III; presets in `kinefuse.config`, the haptic tensor
    in `kinefuse.haptic_layout`).

    Attributes:
        encoder: a name in the encoder registry (`kinefuse.models.registry`), "vonly" included (checked when
            the model is built).
        preset: name of the size preset these sizes came from (informational once built).
        crop_px: side S of the rendered/observed crops, px; must be 8 * tokens_side.
        tokens_side: side of the stride-8 visual token grid (L = tokens_side**2 visual tokens).
        dim: token width D.
        heads: attention heads H in every attention layer.
        hand_name: name of the hand the haptic layout came from.
        n_fingers: F.
        joint_finger: (J,) finger of each joint, finger-major (non-decreasing).
        joint_index_in_finger: (J,) 0..n_f-1 proximal->distal within each finger.
        pair_features: (F, F, P) finger-pair graph features (hop distance, opposition, adjacency, ...).
        pair_feature_names: names of the P features.
        tau: haptic history steps.
        n_channels: haptic channels C: the 7 of `HAPTIC_CHANNELS`, and the 8 touch channels after them with
            `touch` (15).
        n_translation_cm: per-axis bound n of the translation update, cm (dt = tanh(.) * n).
        crop_ratio: crop half-side = diameter * crop_ratio / 2, at the hypothesis depth.
        visual_widths: CNN widths (stem, stage 1 shared A/B, stage 2 after the stride-8 conv); () = derived
            from dim: (D/8, D/4, D) with a floor of 16, i.e. FoundationPose's 64/128/512 at D=512.
        intra_layers: intra-finger (masked) attention layers (kinefuse, joint16).
        inter_layers: inter-finger attention layers (kinefuse graph layers, joint16, finger_mlp).
        ffn_mult: feed-forward width = ffn_mult * dim in every transformer layer (FoundationPose: 1).
        bias_hidden: hidden width of the pair-feature -> per-head bias MLP.
        dropout: dropout in transformer layers.
        masked_modalities: haptic modalities zeroed (after normalisation) in every forward, for ablations
            trained without them: subset of "proprio", "ft", "contact", "all".
        normalizer_per_joint: haptic statistics per joint and channel (True) or per channel only.
        gated: the gated dual-head variant (paper III-D, not used for its results): a haptic-only head and a
            per-sample confidence gate g blending fused and haptic-only updates, g * fused + (1 - g) * haptic.
        readout: how the heads pool their tokens. "mean" (the paper): one mean over the fused sequence
            [v; h] and one output layer, so the n_haptic tokens weigh n_haptic / (L + n_haptic) of it (4 of 68
            at the cpu preset). "split": the visual and the haptic tokens are pooled apart, each mean through
            its own output weights, summed before the head's nonlinearity (dt = tanh(W_v mean(z_v) +
            W_h mean(z_h)) * n): the haptic tokens keep a readout of their own whatever their number, and a
            V-only refiner, with no haptic tokens, is the same model as under "mean".
        focus: how the visual stream finds the tool in the observed crop. "seg" (the default of
            `from_preset`): a small segmentation network predicts the tool's mask from the rendered and
            observed crops (vision only; supervised by the simulator's mask in training) and the observed
            crop is multiplied by it before the encoder. "none": the observed crop as it is (checkpoints
            from before the focus existed).
    """

    encoder: str
    preset: str
    crop_px: int
    tokens_side: int
    dim: int
    heads: int
    hand_name: str
    n_fingers: int
    joint_finger: tuple[int, ...]
    joint_index_in_finger: tuple[int, ...]
    pair_features: tuple
    pair_feature_names: tuple[str, ...] = ()
    tau: int = TAU_DEFAULT
    n_channels: int = len(HAPTIC_CHANNELS)
    n_translation_cm: float = 1.0
    crop_ratio: float = 1.2
    visual_widths: tuple[int, ...] = ()
    intra_layers: int = 2
    inter_layers: int = 2
    ffn_mult: float = 1.0
    bias_hidden: int = 32
    dropout: float = 0.0
    masked_modalities: tuple[str, ...] = ()
    normalizer_per_joint: bool = True
    gated: bool = False
    focus: str = "none"
    touch: bool = False
    readout: str = "mean"

    def __post_init__(self) -> None:
        # the encoder name is checked where the model is built (`Refiner`, in `kinefuse.models.registry`):
        # the registry imports the encoders, which read this config, so this module does not import it
        for name in (
            "crop_px",
            "tokens_side",
            "dim",
            "heads",
            "n_fingers",
            "tau",
            "n_channels",
            "bias_hidden",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                raise InputError(f"RefinerConfig.{name}: expected a positive int, got {v!r}")
        for name in ("intra_layers", "inter_layers"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise InputError(f"RefinerConfig.{name}: expected an int >= 0, got {v!r}")
        if not isinstance(self.touch, bool):
            raise InputError(f"RefinerConfig.touch: expected true or false, got {self.touch!r}")
        if self.touch and self.encoder == "vonly":
            raise InputError("RefinerConfig.touch: V-only reads no haptics, so it has no touch channels")
        n_channels = len(HAPTIC_CHANNELS) + (N_TOUCH if self.touch else 0)
        if self.n_channels != n_channels:
            raise InputError(
                f"RefinerConfig.n_channels: the haptic tensor has {n_channels} channels "
                f"({'with' if self.touch else 'without'} the touch ones), got {self.n_channels}"
            )
        if self.crop_px != 8 * self.tokens_side:
            raise InputError(
                f"RefinerConfig: crop_px {self.crop_px} must be 8 x tokens_side {self.tokens_side}"
            )
        if self.dim % self.heads:
            raise InputError(f"RefinerConfig: dim {self.dim} not divisible by heads {self.heads}")
        for name in ("n_translation_cm", "crop_ratio", "ffn_mult"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"RefinerConfig.{name}: expected a finite number > 0, got {v!r}")
        if not (0.0 <= float(self.dropout) < 1.0):
            raise InputError(f"RefinerConfig.dropout: expected 0 <= dropout < 1, got {self.dropout!r}")
        jf = _int_tuple(self.joint_finger, "joint_finger")
        ji = _int_tuple(self.joint_index_in_finger, "joint_index_in_finger")
        object.__setattr__(self, "joint_finger", jf)
        object.__setattr__(self, "joint_index_in_finger", ji)
        if not jf or len(jf) != len(ji):
            raise InputError(
                f"RefinerConfig: joint_finger ({len(jf)}) and joint_index_in_finger ({len(ji)}) "
                "must be non-empty and of equal length"
            )
        if list(jf) != sorted(jf) or set(jf) != set(range(self.n_fingers)):
            raise InputError(
                f"RefinerConfig.joint_finger: must be finger-major and cover fingers "
                f"0..{self.n_fingers - 1}, got {jf}"
            )
        for f in range(self.n_fingers):
            idx = [ji[j] for j in range(len(jf)) if jf[j] == f]
            if idx != list(range(len(idx))):
                raise InputError(
                    f"RefinerConfig.joint_index_in_finger: finger {f} must count 0..n-1 "
                    f"proximal->distal, got {idx}"
                )
        pf = np.asarray(self.pair_features, dtype=np.float64)
        if pf.ndim != 3 or pf.shape[:2] != (self.n_fingers, self.n_fingers) or pf.shape[2] < 1:
            raise InputError(
                f"RefinerConfig.pair_features: expected shape (F, F, P) with F={self.n_fingers}, "
                f"got {pf.shape}"
            )
        if not np.all(np.isfinite(pf)):
            raise InputError("RefinerConfig.pair_features: contains NaN or inf")
        object.__setattr__(self, "pair_features", _nested_tuple(pf.tolist()))
        names = tuple(str(n) for n in self.pair_feature_names)
        if names and len(names) != pf.shape[2]:
            raise InputError(
                f"RefinerConfig.pair_feature_names: {len(names)} names for {pf.shape[2]} features"
            )
        object.__setattr__(self, "pair_feature_names", names)
        widths = _int_tuple(self.visual_widths, "visual_widths")
        if widths and (len(widths) != 3 or min(widths) <= 0):
            raise InputError(f"RefinerConfig.visual_widths: expected 3 positive ints or (), got {widths}")
        object.__setattr__(self, "visual_widths", widths)
        mods = (
            (self.masked_modalities,) if isinstance(self.masked_modalities, str) else self.masked_modalities
        )
        mods = tuple(str(m) for m in mods)
        bad = [m for m in mods if m not in MODALITIES]
        if bad:
            raise InputError(
                f"RefinerConfig.masked_modalities: unknown {bad} (choose from {', '.join(MODALITIES)})"
            )
        object.__setattr__(self, "masked_modalities", mods)
        if self.focus not in FOCUS_MODES:
            raise InputError(f"RefinerConfig.focus: {self.focus!r} (choose from {', '.join(FOCUS_MODES)})")
        if self.readout not in READOUTS:
            raise InputError(f"RefinerConfig.readout: {self.readout!r} (choose from {', '.join(READOUTS)})")
        if self.gated and self.encoder == "vonly":
            raise InputError(
                "RefinerConfig.gated: the gated dual-head variant needs a haptic encoder, not vonly"
            )

    # --- derived sizes --------------------------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return len(self.joint_finger)

    @property
    def joints_per_finger(self) -> tuple[int, ...]:
        return tuple(self.joint_finger.count(f) for f in range(self.n_fingers))

    @property
    def max_joints_per_finger(self) -> int:
        return max(self.joints_per_finger)

    @property
    def n_pair_features(self) -> int:
        return len(self.pair_features[0][0])

    @property
    def n_visual_tokens(self) -> int:
        return self.tokens_side**2

    @property
    def trans_norm_m(self) -> float:
        """Per-axis translation bound n in metres."""
        return self.n_translation_cm / 100.0

    @property
    def widths(self) -> tuple[int, int, int]:
        if self.visual_widths:
            return tuple(self.visual_widths)  # type: ignore[return-value]
        return (max(16, self.dim // 8), max(16, self.dim // 4), self.dim)

    @property
    def haptic_features(self) -> int:
        """Per-joint feature size tau * C (28 for the tensor of `kinefuse.haptic_layout`)."""
        return self.tau * self.n_channels

    # --- construction and serialisation ---------------------------------------------------------------------
    @classmethod
    def from_preset(cls, encoder: str, preset: str, hand_spec, **overrides) -> RefinerConfig:
        """Sizes from `kinefuse.config.PRESETS[preset]`, haptic layout from a HandSpec, then `overrides`."""
        p = get_preset(preset)
        kw = dict(
            encoder=encoder,
            preset=p.name,
            crop_px=p.crop_px,
            tokens_side=p.tokens_side,
            dim=p.dim,
            heads=p.heads,
            hand_name=str(hand_spec.name),
            n_fingers=int(hand_spec.n_fingers),
            joint_finger=tuple(int(v) for v in np.asarray(hand_spec.joint_finger)),
            joint_index_in_finger=tuple(int(v) for v in np.asarray(hand_spec.joint_index_in_finger)),
            pair_features=np.asarray(hand_spec.pair_features, dtype=np.float64).tolist(),
            pair_feature_names=tuple(hand_spec.pair_feature_names),
            focus="seg",
        )
        unknown = set(overrides) - {f.name for f in fields(cls)}
        if unknown:
            raise InputError(f"RefinerConfig: unknown fields {sorted(unknown)}")
        kw.update(overrides)
        if kw.get("touch") is True and "n_channels" not in overrides:
            kw["n_channels"] = len(HAPTIC_CHANNELS) + N_TOUCH
        return cls(**kw)

    def to_dict(self) -> dict:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_dict(cls, d: dict) -> RefinerConfig:
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise InputError(f"RefinerConfig: unknown fields {sorted(unknown)} in config")
        kw = {}
        for k, v in d.items():
            kw[k] = tuple(v) if isinstance(v, list) and k != "pair_features" else v
        return cls(**kw)

    @classmethod
    def from_json(cls, text: str) -> RefinerConfig:
        return cls.from_dict(json.loads(text))


def _nested_tuple(x):
    return tuple(_nested_tuple(v) for v in x) if isinstance(x, list | tuple) else float(x)
