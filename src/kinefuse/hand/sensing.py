"""Sensing layout of a hand: which links carry fingertip contact sensors and which joints carry 3-axis F/T.

The layout lives in a small JSON file next to the URDF, named `<urdf stem>.sensing.json`, and refers to the
URDF only by link and joint names. Schema (`kinefuse.hand.sensing/1`)::

    {
      "schema": "kinefuse.hand.sensing/1",  # required, exactly this string
      "hand": "kinefuse_hand",              # optional, informative
      "palm_link": "palm",                  # optional; default: the URDF root link
      "fingers": [                          # required, non-empty; this order is the HandSpec finger order
        {
          "name": "index",                  # optional; default: the tip link name
          "tip_link": "index_tip",          # required: the finger's tip link (a leaf or a link on a chain)
          "contact": true,                  # optional, default true: binary contact sensor on the tip link
          "ft_joints": ["index_joint_3"],   # optional, default []: joints of this finger with 3-axis F/T
          "tip_radius_m": 0.012             # optional; default: radius of the tip link's sphere collision
        }
      ]
    }

F/T is the 3-axis force (N) transmitted through the named joint, i.e. what a force sensor at the joint origin
on the joint's child link measures, in the child link's axes. The contact sensor belongs to the joint whose
child link is the tip link, or, when the tip link hangs off a fixed joint, to the last actuated joint above
it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from kinefuse.errors import InputError

SENSING_SCHEMA = "kinefuse.hand.sensing/1"
_FINGER_KEYS = {"name", "tip_link", "contact", "ft_joints", "tip_radius_m"}
_TOP_KEYS = {"schema", "hand", "palm_link", "fingers"}


@dataclass(frozen=True)
class FingerSensing:
    """One finger's entry in a sensing layout.

    Attributes:
        name: finger name.
        tip_link: URDF name of the finger's tip link.
        contact: whether the tip link carries a binary contact sensor.
        ft_joints: URDF names of this finger's joints with 3-axis F/T.
        tip_radius_m: fingertip radius (m), or None to take it from the tip link's sphere collision.
    """

    name: str
    tip_link: str
    contact: bool = True
    ft_joints: tuple[str, ...] = ()
    tip_radius_m: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"sensing finger name {self.name!r}: must be a non-empty string")
        if not isinstance(self.tip_link, str) or not self.tip_link:
            raise InputError(f"sensing finger {self.name!r}: tip_link must be a non-empty string")
        if not isinstance(self.contact, bool):
            raise InputError(f"sensing finger {self.name!r}: contact must be true or false")
        if not all(isinstance(j, str) and j for j in self.ft_joints):
            raise InputError(f"sensing finger {self.name!r}: ft_joints must be a list of joint names")
        if len(set(self.ft_joints)) != len(self.ft_joints):
            raise InputError(f"sensing finger {self.name!r}: ft_joints lists a joint twice")
        if self.tip_radius_m is not None:
            r = self.tip_radius_m
            if isinstance(r, bool) or not isinstance(r, int | float) or not 0.0 < float(r) < 1.0:
                raise InputError(f"sensing finger {self.name!r}: tip_radius_m must be a number in (0, 1) m")


@dataclass(frozen=True)
class SensingLayout:
    """A hand's sensing layout (see the module docstring for the file schema).

    Attributes:
        fingers: one entry per finger, in HandSpec order.
        palm_link: URDF name of the palm link, or None for the URDF root.
        hand: informative hand name, or None.
        path: the file it was read from, or None when inferred.
    """

    fingers: tuple[FingerSensing, ...]
    palm_link: str | None = None
    hand: str | None = None
    path: Path | None = None

    def __post_init__(self) -> None:
        where = self.path or "sensing layout"
        if not self.fingers:
            raise InputError(f"{where}: 'fingers' must list at least one finger")
        names = [f.name for f in self.fingers]
        if len(set(names)) != len(names):
            raise InputError(f"{where}: finger names must be unique, got {names}")
        tips = [f.tip_link for f in self.fingers]
        if len(set(tips)) != len(tips):
            raise InputError(f"{where}: tip links must be unique, got {tips}")
        if self.palm_link is not None and (not isinstance(self.palm_link, str) or not self.palm_link):
            raise InputError(f"{where}: palm_link must be a non-empty string")


def load_sensing(path: str | Path) -> SensingLayout:
    """Read and check a sensing layout file (schema in the module docstring).

    Args:
        path: the JSON file.

    Returns:
        The layout; names are checked against a URDF later, by `load_hand`.

    Raises:
        InputError: missing file, bad JSON, or a field of the wrong type.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: sensing file not found")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: top level must be a JSON object")
    if data.get("schema") != SENSING_SCHEMA:
        raise InputError(f"{path}: 'schema' must be {SENSING_SCHEMA!r}, got {data.get('schema')!r}")
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise InputError(f"{path}: unknown keys {sorted(unknown)} (allowed: {sorted(_TOP_KEYS)})")
    fingers_raw = data.get("fingers")
    if not isinstance(fingers_raw, list) or not fingers_raw:
        raise InputError(f"{path}: 'fingers' must be a non-empty list")
    fingers = []
    for k, entry in enumerate(fingers_raw):
        if not isinstance(entry, dict):
            raise InputError(f"{path}: fingers[{k}] must be an object")
        unknown = set(entry) - _FINGER_KEYS
        if unknown:
            raise InputError(f"{path}: fingers[{k}] has unknown keys {sorted(unknown)}")
        if "tip_link" not in entry:
            raise InputError(f"{path}: fingers[{k}] ({entry.get('name', 'unnamed')}) has no tip_link")
        ft = entry.get("ft_joints", [])
        if not isinstance(ft, list):
            raise InputError(f"{path}: fingers[{k}].ft_joints must be a list of joint names")
        try:
            fingers.append(
                FingerSensing(
                    name=entry.get("name", entry["tip_link"]),
                    tip_link=entry["tip_link"],
                    contact=entry.get("contact", True),
                    ft_joints=tuple(ft),
                    tip_radius_m=entry.get("tip_radius_m"),
                )
            )
        except InputError as exc:
            raise InputError(f"{path}: {exc}") from None
    hand = data.get("hand")
    if hand is not None and not isinstance(hand, str):
        raise InputError(f"{path}: 'hand' must be a string")
    try:
        return SensingLayout(fingers=tuple(fingers), palm_link=data.get("palm_link"), hand=hand, path=path)
    except InputError as exc:
        raise InputError(str(exc) if str(path) in str(exc) else f"{path}: {exc}") from None
