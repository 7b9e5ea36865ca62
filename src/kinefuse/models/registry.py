"""The encoder registry: every refiner encoder's name, its display name in reports, and its haptic encoder.

Adding an encoder is one module under `kinefuse/models/haptic/` (a `HapticEncoder` subclass) and one
`register_encoder` line below, or one call from outside the package; everything that names encoders reads this
registry: `Refiner` (it checks its config's encoder), `make_model`, `kinefuse train`, `kinefuse experiment`,
the experiment report. "vonly" (the visual refiner alone) is the entry without a haptic encoder.
"""

from __future__ import annotations

from dataclasses import dataclass

from kinefuse.errors import InputError
from kinefuse.models.haptic.finger_mlp import FingerMLPEncoder
from kinefuse.models.haptic.joint16 import Joint16Encoder
from kinefuse.models.haptic.kinefuse import KineFuseEncoder
from kinefuse.models.haptic.naive import NaiveEncoder
from kinefuse.models.haptic.tokenizer import HapticEncoder

__all__ = [
    "HAPTIC_ENCODERS",
    "VONLY",
    "EncoderEntry",
    "display_name",
    "encoder_names",
    "fused_encoder_names",
    "get_encoder",
    "register_encoder",
    "unregister_encoder",
]

VONLY = "vonly"


@dataclass(frozen=True)
class EncoderEntry:
    """One registered encoder.

    Attributes:
        name: the name used by `--encoder`, config.json and the run folders ("kinefuse").
        display_name: its name in tables and plots ("KineFuse").
        haptic: the `HapticEncoder` subclass, built as `haptic(cfg)`; None for V-only.
    """

    name: str
    display_name: str
    haptic: type[HapticEncoder] | None


_REGISTRY: dict[str, EncoderEntry] = {}
#: Haptic encoders by name (every entry but V-only), kept in step with the registry.
HAPTIC_ENCODERS: dict[str, type[HapticEncoder]] = {}


def register_encoder(name: str, display_name: str, haptic: type[HapticEncoder] | None) -> EncoderEntry:
    """Add an encoder; its name must be new, its class a `HapticEncoder` (None only for V-only)."""
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"encoder name {name!r}: must be an identifier (it names run folders and flags)")
    if name in _REGISTRY:
        raise ValueError(f"encoder {name!r} is already registered")
    if (haptic is None) != (name == VONLY):
        raise ValueError(f"encoder {name!r}: only {VONLY!r} has no haptic encoder")
    if haptic is not None and not (isinstance(haptic, type) and issubclass(haptic, HapticEncoder)):
        raise ValueError(f"encoder {name!r}: {haptic!r} is not a HapticEncoder subclass")
    entry = EncoderEntry(name, display_name, haptic)
    _REGISTRY[name] = entry
    if haptic is not None:
        HAPTIC_ENCODERS[name] = haptic
    return entry


def unregister_encoder(name: str) -> None:
    """Remove an encoder added with `register_encoder` (tests); the built-in ones stay."""
    if name in _BUILTIN:
        raise ValueError(f"encoder {name!r} is built in")
    _REGISTRY.pop(name, None)
    HAPTIC_ENCODERS.pop(name, None)


def encoder_names() -> tuple[str, ...]:
    """Every registered encoder, V-only first, in registration order."""
    return tuple(_REGISTRY)


def fused_encoder_names() -> tuple[str, ...]:
    """The encoders with a haptic branch (all but V-only)."""
    return tuple(n for n in _REGISTRY if n != VONLY)


def get_encoder(name: str, flag: str = "--encoder") -> EncoderEntry:
    """The entry of `name`, or InputError naming `flag` and the registered encoders."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise InputError(f"{flag} {name!r}: unknown encoder (choose from {', '.join(_REGISTRY)})") from None


def display_name(name: str) -> str:
    """The name of encoder `name` in tables and plots ("kinefuse" -> "KineFuse")."""
    return get_encoder(name).display_name


# ---- the encoders: one line each ---------------------------------------------------------------------------
register_encoder(VONLY, "V-only", None)
register_encoder("naive", "Naive", NaiveEncoder)
register_encoder("finger_mlp", "FingerMLP", FingerMLPEncoder)
register_encoder("joint16", "16-token", Joint16Encoder)
register_encoder("kinefuse", "KineFuse", KineFuseEncoder)
_BUILTIN = frozenset(_REGISTRY)
