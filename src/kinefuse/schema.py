"""Episode schema: the names, dtypes, shapes and units of everything stored in one episode file.

A contract of the whole package, below every layer: the simulator writes episodes with these names
(`kinefuse.sim`), `kinefuse.data` stores, reads and validates them.

One HDF5 file holds one episode of T frames (docs/dataset.md). Every dataset and attribute name used anywhere
in the code base is a constant of this module; `validate_episode` checks a whole episode against the specs and
raises `InputError` naming the first offending key.

Shape symbols: T frames, H x W pixels, J joints (finger-major, proximal -> distal, as HandSpec orders them).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from kinefuse.errors import InputError

# Bump SCHEMA_VERSION when a key, dtype, shape or unit changes; readers refuse files of another version.
SCHEMA_VERSION = 1
# Bump GENERATOR_VERSION when the generator's output for a given seed changes.
GENERATOR_VERSION = "kinefuse-generate-1"

FILE_SUFFIX = ".h5"

# ---- per-frame datasets ------------------------------------------------------------------------------------
RGB = "rgb"  # (T, H, W, 3) uint8, sRGB
DEPTH = "depth"  # (T, H, W) float32, metres along the optical axis, 0 = invalid
MASK = "mask"  # (T, H, W) uint8, 1 where the tool is visible, 0 elsewhere
VISIBLE_FRACTION = "visible_fraction"  # (T,) float32 in [0, 1]: visible / unoccluded tool pixels
T_CAM_OBJ = "T_cam_obj"  # (T, 4, 4) float64, tool pose in the camera frame (OpenCV axes), metres
JOINT_POS = "joint_pos"  # (T, J) float64, rad
JOINT_VEL = "joint_vel"  # (T, J) float64, rad/s
CONTACT = "contact"  # (T, J) uint8 in {0, 1}; 0 on joints without a contact sensor
FORCE = "force"  # (T, J, 3) float64, N, in the joint's child-link frame; 0 where ft_available = 0
FT_AVAILABLE = "ft_available"  # (T, J) uint8 in {0, 1}: joint carries a 3-axis F/T sensor
TIMESTAMPS = "timestamps"  # (T,) float64, s since the episode start, strictly increasing
PENETRATION_M = "penetration_m"  # (T,) float32, deepest hand-tool interpenetration, metres (>= 0)

# ---- per-episode datasets ----------------------------------------------------------------------------------
K = "K"  # (3, 3) float64 pinhole intrinsics, pixels
T_CAM_PALM = "T_cam_palm"  # (4, 4) float64, palm frame in the camera frame (fixed wrist camera), metres

# ---- attributes (on the file's root group) -----------------------------------------------------------------
ATTR_HAND_NAME = "hand_name"  # str
ATTR_HAND_URDF_SHA256 = "hand_urdf_sha256"  # str, 64 hex digits: sha256 of the URDF file's bytes
ATTR_OBJECT_NAME = "object_name"  # str, a kinefuse.objects tool name
ATTR_OCCLUDERS = "occluders"  # str, JSON list of occluder primitives ([] = clean episode)
ATTR_SEED = "seed"  # int, the simulator seed of this episode
ATTR_GENERATOR_VERSION = "generator_version"  # str
ATTR_SCHEMA_VERSION = "schema_version"  # int
ATTR_FPS = "fps"  # float, camera rate (Hz)
ATTR_DROPPED = "dropped"  # int, 1 if the tool left the grasp during the episode, else 0
# optional attributes (written by `kinefuse generate`; readers must not require them)
ATTR_SPLIT = "split"  # str: "train", "val" or "test"
ATTR_EPISODE_ID = "episode_id"  # str, e.g. "train_00003"
ATTR_EPISODE_INDEX = "episode_index"  # int, index within its split
ATTR_JOINT_NAMES = "joint_names"  # str, JSON list of J joint names
ATTR_FINGER_NAMES = "finger_names"  # str, JSON list of F finger names
ATTR_JOINT_FINGER = "joint_finger"  # str, JSON list of J finger indices
ATTR_SIM_CONFIG = "sim_config"  # str, JSON of the kinefuse.sim EpisodeConfig
ATTR_SIM_ATTRS = "sim_attrs"  # str, JSON of any further simulator attributes

SPLITS = ("train", "val", "test")
_HEX64 = re.compile(r"^[0-9a-f]{64}$")


@dataclass(frozen=True)
class ArraySpec:
    """Dtype and symbolic shape of one stored array.

    Attributes:
        name: dataset name in the file.
        dtype: stored dtype.
        shape: symbolic shape; str entries are shared symbols ("T", "H", "W", "J"), ints are fixed sizes.
        per_frame: True when the first axis is the frame axis T.
        image: True for the (T, H, W, ...) image stacks (chunked one frame per chunk, compressed).
        binary: True when every value must be 0 or 1.
        units: human-readable units, for docs and errors.
    """

    name: str
    dtype: np.dtype
    shape: tuple[str | int, ...]
    per_frame: bool
    image: bool = False
    binary: bool = False
    units: str = ""


ARRAY_SPECS: dict[str, ArraySpec] = {
    s.name: s
    for s in (
        ArraySpec(RGB, np.dtype(np.uint8), ("T", "H", "W", 3), True, image=True, units="sRGB 0-255"),
        ArraySpec(DEPTH, np.dtype(np.float32), ("T", "H", "W"), True, image=True, units="m, 0 = invalid"),
        ArraySpec(MASK, np.dtype(np.uint8), ("T", "H", "W"), True, image=True, binary=True, units="0/1"),
        ArraySpec(VISIBLE_FRACTION, np.dtype(np.float32), ("T",), True, units="fraction 0-1"),
        ArraySpec(T_CAM_OBJ, np.dtype(np.float64), ("T", 4, 4), True, units="SE(3), m"),
        ArraySpec(JOINT_POS, np.dtype(np.float64), ("T", "J"), True, units="rad"),
        ArraySpec(JOINT_VEL, np.dtype(np.float64), ("T", "J"), True, units="rad/s"),
        ArraySpec(CONTACT, np.dtype(np.uint8), ("T", "J"), True, binary=True, units="0/1"),
        ArraySpec(FORCE, np.dtype(np.float64), ("T", "J", 3), True, units="N"),
        ArraySpec(FT_AVAILABLE, np.dtype(np.uint8), ("T", "J"), True, binary=True, units="0/1"),
        ArraySpec(TIMESTAMPS, np.dtype(np.float64), ("T",), True, units="s"),
        ArraySpec(PENETRATION_M, np.dtype(np.float32), ("T",), True, units="m"),
        ArraySpec(K, np.dtype(np.float64), (3, 3), False, units="px"),
        ArraySpec(T_CAM_PALM, np.dtype(np.float64), (4, 4), False, units="SE(3), m"),
    )
}
IMAGE_KEYS = tuple(k for k, s in ARRAY_SPECS.items() if s.image)
PER_FRAME_KEYS = tuple(k for k, s in ARRAY_SPECS.items() if s.per_frame)
# per-frame arrays small enough to read whole (everything except the image stacks)
LOWDIM_KEYS = tuple(k for k in PER_FRAME_KEYS if k not in IMAGE_KEYS)

# attribute name -> python type(s) accepted
REQUIRED_ATTRS: dict[str, tuple[type, ...]] = {
    ATTR_HAND_NAME: (str,),
    ATTR_HAND_URDF_SHA256: (str,),
    ATTR_OBJECT_NAME: (str,),
    ATTR_OCCLUDERS: (str,),
    ATTR_SEED: (int,),
    ATTR_GENERATOR_VERSION: (str,),
    ATTR_SCHEMA_VERSION: (int,),
    ATTR_FPS: (int, float),
    ATTR_DROPPED: (int,),
}
OPTIONAL_ATTRS: dict[str, tuple[type, ...]] = {
    ATTR_SPLIT: (str,),
    ATTR_EPISODE_ID: (str,),
    ATTR_EPISODE_INDEX: (int,),
    ATTR_JOINT_NAMES: (str,),
    ATTR_FINGER_NAMES: (str,),
    ATTR_JOINT_FINGER: (str,),
    ATTR_SIM_CONFIG: (str,),
    ATTR_SIM_ATTRS: (str,),
}
JSON_ATTRS = (
    ATTR_OCCLUDERS,
    ATTR_JOINT_NAMES,
    ATTR_FINGER_NAMES,
    ATTR_JOINT_FINGER,
    ATTR_SIM_CONFIG,
    ATTR_SIM_ATTRS,
)


def normalize_attr(name: str, value: Any) -> Any:
    """Turn an attribute read from HDF5 (numpy scalar, bytes) into a plain python value (str, int, float)."""
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bool):
        return int(value)
    return value


def occluder_list(attrs: dict) -> list:
    """The occluder primitives of an episode (the decoded `occluders` attribute); [] for a clean episode."""
    try:
        value = json.loads(attrs[ATTR_OCCLUDERS])
    except (KeyError, TypeError, json.JSONDecodeError) as exc:
        raise InputError(f"attribute {ATTR_OCCLUDERS!r}: not a JSON list ({exc})") from None
    if not isinstance(value, list):
        raise InputError(f"attribute {ATTR_OCCLUDERS!r}: expected a JSON list, got {type(value).__name__}")
    return value


def is_occluded(attrs: dict) -> bool:
    """True when the episode has at least one physical occluder between the camera and the tool."""
    return len(occluder_list(attrs)) > 0


def validate_attrs(attrs: dict, where: str = "episode") -> dict:
    """Check the episode attributes; return them normalised to plain python values.

    Raises:
        InputError: naming `where` and the attribute when one is missing, of the wrong type or malformed.
    """
    out = {k: normalize_attr(k, v) for k, v in attrs.items()}
    for name, types in {**REQUIRED_ATTRS, **OPTIONAL_ATTRS}.items():
        if name not in out:
            if name in REQUIRED_ATTRS:
                raise InputError(f"{where}: attribute {name!r} is missing")
            continue
        value = out[name]
        if not isinstance(value, types) or isinstance(value, bool):
            raise InputError(
                f"{where}: attribute {name!r} must be {'/'.join(t.__name__ for t in types)}, "
                f"got {type(value).__name__}"
            )
    if out[ATTR_SCHEMA_VERSION] != SCHEMA_VERSION:
        raise InputError(
            f"{where}: attribute {ATTR_SCHEMA_VERSION!r} is {out[ATTR_SCHEMA_VERSION]}, "
            f"this kinefuse reads schema {SCHEMA_VERSION}"
        )
    if not _HEX64.match(out[ATTR_HAND_URDF_SHA256]):
        raise InputError(f"{where}: attribute {ATTR_HAND_URDF_SHA256!r} must be 64 lowercase hex digits")
    if not out[ATTR_FPS] > 0:
        raise InputError(f"{where}: attribute {ATTR_FPS!r} must be > 0, got {out[ATTR_FPS]}")
    if out[ATTR_DROPPED] not in (0, 1):
        raise InputError(f"{where}: attribute {ATTR_DROPPED!r} must be 0 or 1, got {out[ATTR_DROPPED]}")
    if not out[ATTR_OBJECT_NAME]:
        raise InputError(f"{where}: attribute {ATTR_OBJECT_NAME!r} is empty")
    if ATTR_SPLIT in out and out[ATTR_SPLIT] not in SPLITS:
        raise InputError(f"{where}: attribute {ATTR_SPLIT!r} is {out[ATTR_SPLIT]!r}, not one of {SPLITS}")
    for name in JSON_ATTRS:
        if name in out:
            try:
                json.loads(out[name])
            except json.JSONDecodeError as exc:
                raise InputError(f"{where}: attribute {name!r} is not valid JSON ({exc.msg})") from None
    occluder_list(out)
    return out


def _check_se3(name: str, T: np.ndarray, where: str, tol: float = 1e-6) -> None:
    """Check that every ...x4x4 matrix is a rigid transform (orthonormal, det +1, last row 0 0 0 1)."""
    R = T[..., :3, :3]
    bottom = T[..., 3, :]
    if not np.allclose(bottom, np.array([0.0, 0.0, 0.0, 1.0]), atol=tol):
        raise InputError(f"{where}: {name!r} last row must be [0, 0, 0, 1]")
    err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(initial=0.0)
    if err > tol * 100 or np.any(np.linalg.det(R) <= 0):
        raise InputError(f"{where}: {name!r} rotation part is not a rotation (|R^T R - I| = {err:.2g})")


def validate_array(key: str, a: np.ndarray, dims: dict[str, int], where: str = "episode") -> None:
    """Check one array against its spec; `dims` maps shape symbols to sizes and is filled as they are met.

    Float arrays may be float32 or float64 (they are stored in the spec dtype); 0/1 arrays may be bool or any
    integer dtype.

    Raises:
        InputError: naming `where` and `key`.
    """
    spec = ARRAY_SPECS[key]
    a = np.asarray(a)
    kind = spec.dtype.kind
    ok = (
        (kind == "f" and a.dtype.kind == "f" and a.dtype.itemsize >= 4)
        or (spec.binary and a.dtype.kind in "biu")
        or (a.dtype == spec.dtype)
    )
    if not ok:
        raise InputError(f"{where}: array {key!r} has dtype {a.dtype}, expected {spec.dtype}")
    if a.ndim != len(spec.shape):
        raise InputError(f"{where}: array {key!r} has shape {a.shape}, expected {_fmt_shape(spec.shape)}")
    for axis, (sym, n) in enumerate(zip(spec.shape, a.shape, strict=True)):
        if isinstance(sym, int):
            if n != sym:
                raise InputError(
                    f"{where}: array {key!r} has shape {a.shape}, expected {_fmt_shape(spec.shape)}"
                )
        elif dims.setdefault(sym, n) != n:
            raise InputError(
                f"{where}: array {key!r} axis {axis} ({sym}) is {n}, other arrays have {sym} = {dims[sym]}"
            )
    if kind == "f" and not np.all(np.isfinite(a)):
        raise InputError(f"{where}: array {key!r} has non-finite values")
    if spec.binary and a.size and (a.min() < 0 or a.max() > 1):
        raise InputError(f"{where}: array {key!r} must hold only 0 and 1")
    if key == DEPTH and a.size and a.min() < 0:
        raise InputError(f"{where}: array {key!r} has negative values (metres, 0 = invalid)")
    if key == VISIBLE_FRACTION and a.size and (a.min() < 0 or a.max() > 1):
        raise InputError(f"{where}: array {key!r} must lie in [0, 1]")
    if key == PENETRATION_M and a.size and a.min() < 0:
        raise InputError(f"{where}: array {key!r} must be >= 0 (metres)")
    if key == TIMESTAMPS and a.size > 1 and not np.all(np.diff(a.astype(np.float64)) > 0):
        raise InputError(f"{where}: array {key!r} must be strictly increasing")
    if key in (T_CAM_OBJ, T_CAM_PALM):
        _check_se3(key, a.astype(np.float64), where)
    if key == K:
        k = a.astype(np.float64)
        if not (k[0, 0] > 0 and k[1, 1] > 0 and k[2, 2] == 1 and k[1, 0] == 0 and np.all(k[2, :2] == 0)):
            raise InputError(f"{where}: array {key!r} is not a pinhole matrix [[fx,s,cx],[0,fy,cy],[0,0,1]]")


def validate_arrays(arrays: dict[str, np.ndarray], where: str = "episode") -> dict[str, int]:
    """Check keys, dtypes, shapes and value constraints of an episode's arrays.

    Returns the shape symbols {"T", "H", "W", "J"}.

    Raises:
        InputError: naming `where` and the key of the first array that does not match its spec.
    """
    missing = [k for k in ARRAY_SPECS if k not in arrays]
    if missing:
        raise InputError(f"{where}: array {missing[0]!r} is missing")
    unknown = sorted(set(arrays) - set(ARRAY_SPECS))
    if unknown:
        raise InputError(f"{where}: array {unknown[0]!r} is not in schema {SCHEMA_VERSION}")
    dims: dict[str, int] = {}
    for key in ARRAY_SPECS:
        validate_array(key, arrays[key], dims, where)
    if dims["T"] < 1:
        raise InputError(f"{where}: episode has no frames (T = 0)")
    if dims["J"] < 1:
        raise InputError(f"{where}: array {JOINT_POS!r} has no joints (J = 0)")
    check_force_mask(np.asarray(arrays[FORCE]), np.asarray(arrays[FT_AVAILABLE]), where)
    return dims


def check_force_mask(force: np.ndarray, ft_available: np.ndarray, where: str = "episode") -> None:
    """Raise InputError unless force (..., J, 3) is zero wherever ft_available (..., J) is 0."""
    if np.any(force[~ft_available.astype(bool)] != 0):
        raise InputError(f"{where}: array {FORCE!r} must be 0 on joints where {FT_AVAILABLE!r} is 0")


def validate_episode(arrays: dict[str, np.ndarray], attrs: dict, where: str = "episode") -> dict:
    """Check a whole episode against the schema; return the normalised attributes.

    Args:
        arrays: every key of ARRAY_SPECS (see the module constants for shapes and units).
        attrs: every key of REQUIRED_ATTRS, optionally those of OPTIONAL_ATTRS; other keys are rejected.
        where: how to name the episode in error messages (e.g. its file path).

    Raises:
        InputError: naming `where` and the offending key.
    """
    validate_arrays(arrays, where)
    unknown = sorted(set(attrs) - set(REQUIRED_ATTRS) - set(OPTIONAL_ATTRS))
    if unknown:
        raise InputError(f"{where}: attribute {unknown[0]!r} is not in schema {SCHEMA_VERSION}")
    return validate_attrs(attrs, where)


def _fmt_shape(shape: tuple[str | int, ...]) -> str:
    return "(" + ", ".join(str(s) for s in shape) + ")"
