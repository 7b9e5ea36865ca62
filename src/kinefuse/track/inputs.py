"""Validated inputs of the streaming tracker: camera frames and the per-step haptic record.

Every rule raises `TrackerInputError` (a `kinefuse.errors.InputError`) naming the input and the problem,
except the documented graceful case: a haptic stream that stops (a step without a record, or a record older
than `stale_after_s`) is replaced by zeros with `ft_available = 0` and a warning — the paper's sensor-failure
case, which the models are trained for by force-channel dropout.
"""

from __future__ import annotations

import numbers
import warnings
from collections import deque
from dataclasses import dataclass

import numpy as np

from kinefuse.errors import InputError
from kinefuse.haptic_layout import (
    CH_CONTACT,
    CH_FORCE,
    CH_FT_AVAILABLE,
    CH_Q,
    CH_QDOT,
    N_CHANNELS,
    TAU,
    stack_channels,
)

# A depth map whose valid median is above this is taken to be in millimetres, not metres.
MAX_PLAUSIBLE_DEPTH_M = 20.0  # (m)
# The tracker's working range: a tool centre (reset pose) or a fingertip centroid (registration prior) must
# lie at least this far in front of the camera (the registration's nearest hypothesis; nearer, the tool
# overfills any crop) and at most MAX_RANGE_M from it (a hand-eye transform or pose in millimetres).
MIN_TRACK_DEPTH_M = 0.05  # (m)
MAX_RANGE_M = MAX_PLAUSIBLE_DEPTH_M  # (m)
# Physical range of a haptic record (docs/tracking.md, "What the tracker validates"): joint angles within the
# hand's limits widened by this margin (encoder offsets; a value in degrees is far outside), joint speeds and
# force components within these bounds (the simulated hands stay below 10 rad/s and 5 N).
JOINT_LIMIT_MARGIN_RAD = 0.5  # (rad) ~29 deg
MAX_JOINT_SPEED_RAD_S = 100.0  # (rad/s)
MAX_FORCE_N = 500.0  # (N) per axis
# The principal point must lie in the middle half of the image along each axis (a real camera's is within a
# few per cent of the centre; one outside is the intrinsics of another resolution or a zero cx, cy).
PRINCIPAL_POINT_BOX = (0.25, 0.75)  # (fraction of W or H)


class TrackerInputError(InputError):
    """An input to `Tracker.reset` or `Tracker.update` is malformed."""


class HapticStreamWarning(UserWarning):
    """The haptic stream stopped; zeros with ft_available = 0 are used until it resumes."""


def _finite(name: str, a: np.ndarray) -> None:
    if not np.all(np.isfinite(a)):
        raise TrackerInputError(f"{name}: contains NaN or Inf")


def _describe(x) -> str:
    """A short description of a bad value for an error message: its type, and the value when it is small."""
    text = repr(x)
    return type(x).__name__ + (f" {text}" if len(text) <= 40 else "")


def _float_array(name: str, x, what: str) -> np.ndarray:
    """`x` as a float64 array, or TrackerInputError naming the input (strings, ragged lists, None...)."""
    if isinstance(x, str | bytes) or x is None:
        raise TrackerInputError(f"{name}: expected {what}, got {_describe(x)}")
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise TrackerInputError(f"{name}: expected {what}, got {_describe(x)}") from None


def check_seconds(name: str, value) -> float:
    """A finite time in seconds: a real number (int, float, a numpy scalar; not bool, str or an array)."""
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        value = value.item()
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise TrackerInputError(f"{name}: expected a number of seconds, got {_describe(value)}")
    t = float(value)
    if not np.isfinite(t):
        raise TrackerInputError(f"{name}: {value!r} is not finite")
    return t


def check_iterations(iterations) -> int:
    """Refinement passes per frame: an integer >= 1 (2.7 is refused, not truncated)."""
    if isinstance(iterations, bool | np.bool_) or not isinstance(iterations, numbers.Integral):
        raise TrackerInputError(f"iterations: expected an integer >= 1, got {_describe(iterations)}")
    if iterations < 1:
        raise TrackerInputError(f"iterations: expected an integer >= 1, got {iterations}")
    return int(iterations)


def check_image_hw(image_hw) -> tuple[int, int]:
    """(H, W) of the camera's images: two integers >= 1."""
    try:
        hw = tuple(image_hw)
    except TypeError:
        raise TrackerInputError(f"image_hw: expected (H, W), got {_describe(image_hw)}") from None
    if len(hw) != 2 or not all(
        isinstance(v, numbers.Integral) and not isinstance(v, bool | np.bool_) and v >= 1 for v in hw
    ):
        raise TrackerInputError(f"image_hw: expected (H, W), two integers >= 1, got {image_hw!r}")
    return int(hw[0]), int(hw[1])


def check_principal_point(K: np.ndarray, hw: tuple[int, int], source: str = "image") -> None:
    """The principal point (cx, cy) of K must lie in the middle half of the H x W image along each axis
    (`PRINCIPAL_POINT_BOX`): a principal point at a corner, or outside the image, is the intrinsics of
    another resolution."""
    cx, cy = float(K[0, 2]), float(K[1, 2])
    H, W = hw
    lo, hi = PRINCIPAL_POINT_BOX
    if not (0 <= cx <= W and 0 <= cy <= H):
        raise TrackerInputError(
            f"K: principal point (cx, cy) = ({cx:g}, {cy:g}) lies outside the {W}x{H} {source} "
            "(intrinsics of another resolution?)"
        )
    if not (lo * W <= cx <= hi * W and lo * H <= cy <= hi * H):
        raise TrackerInputError(
            f"K: principal point (cx, cy) = ({cx:g}, {cy:g}) is off the centre of the {W}x{H} {source}: it "
            f"must lie within {lo * W:g}-{hi * W:g} x {lo * H:g}-{hi * H:g} px (intrinsics of another "
            "resolution?)"
        )


def check_rgb(rgb: np.ndarray, hw: tuple[int, int] | None = None) -> np.ndarray:
    """An HxWx3 uint8 image (RGB order). `hw` pins the expected size."""
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3:
        raise TrackerInputError(f"rgb: expected HxWx3, got shape {a.shape}")
    if a.dtype != np.uint8:
        raise TrackerInputError(f"rgb: expected dtype uint8, got {a.dtype}")
    if hw is not None and a.shape[:2] != tuple(hw):
        raise TrackerInputError(
            f"rgb: expected {hw[0]}x{hw[1]} (the camera's size), got {a.shape[0]}x{a.shape[1]}"
        )
    return a


def check_depth(depth_m: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """An HxW float depth map in metres, 0 where invalid; millimetres are refused with a hint."""
    a = np.asarray(depth_m)
    if a.ndim != 2 or a.shape != tuple(hw):
        raise TrackerInputError(f"depth: expected shape {tuple(hw)} (aligned to rgb), got {a.shape}")
    if a.dtype.kind != "f":
        raise TrackerInputError(
            f"depth: expected float metres, got dtype {a.dtype} (millimetres? divide by 1000)"
        )
    _finite("depth", a)
    if np.any(a < 0):
        raise TrackerInputError("depth: negative values (use 0 for invalid pixels)")
    sample = a[
        ::8, ::8
    ]  # a 1/64 subsample decides metres vs millimetres; a full median costs ~3 ms per frame
    valid = sample[sample > 0]
    median = float(np.median(valid)) if valid.size else 0.0
    if median > MAX_PLAUSIBLE_DEPTH_M:
        raise TrackerInputError(
            f"depth: median {median:.0f} looks like millimetres; pass metres (divide by 1000)"
        )
    return a.astype(np.float32, copy=False)


def check_pose(name: str, T: np.ndarray, atol: float = 1e-4) -> np.ndarray:
    """A 4x4 rigid transform with an orthonormal rotation (det +1) and last row 0 0 0 1."""
    a = _float_array(name, T, "a 4x4 pose")
    if a.shape != (4, 4):
        raise TrackerInputError(f"{name}: expected a 4x4 pose, got shape {a.shape}")
    _finite(name, a)
    R = a[:3, :3]
    if not (np.allclose(R @ R.T, np.eye(3), atol=atol) and np.isclose(np.linalg.det(R), 1.0, atol=atol)):
        raise TrackerInputError(f"{name}: rotation part is not orthonormal with det +1")
    if not np.allclose(a[3], [0, 0, 0, 1]):
        raise TrackerInputError(f"{name}: last row must be 0 0 0 1")
    return a


def check_pose_in_front(name: str, T: np.ndarray) -> np.ndarray:
    """A valid pose (check_pose) whose centre lies in the tracker's working range along the camera's axis:
    MIN_TRACK_DEPTH_M <= z <= MAX_RANGE_M (a centre off to the side is allowed: the update reports it
    "lost")."""
    from kinefuse.models.crops import MIN_DEPTH_M

    a = check_pose(name, T)
    z = a[2, 3]
    if z <= MIN_DEPTH_M:
        raise TrackerInputError(
            f"{name}: the tool's centre is at z = {z:.3f} m, behind the camera (z must be > "
            f"{MIN_DEPTH_M * 1000:g} mm; a pose of the camera in the tool frame? invert it)"
        )
    if z < MIN_TRACK_DEPTH_M:
        raise TrackerInputError(
            f"{name}: the tool's centre is at z = {z * 1000:.1f} mm, nearer the camera than the tracker "
            f"works (z >= {MIN_TRACK_DEPTH_M * 1000:g} mm)"
        )
    if z > MAX_RANGE_M:
        raise TrackerInputError(
            f"{name}: the tool's centre is at z = {z:.3g} m, beyond the {MAX_RANGE_M:g} m the tracker works "
            "in (millimetres? pass metres)"
        )
    return a


def check_range(name: str, T: np.ndarray) -> None:
    """A pose's translation within MAX_RANGE_M of the camera (a pose in millimetres is refused)."""
    d = float(np.linalg.norm(T[:3, 3]))
    if d > MAX_RANGE_M:
        raise TrackerInputError(
            f"{name}: translation {d:.3g} m from the camera, beyond the {MAX_RANGE_M:g} m the tracker works "
            "in (millimetres? pass metres)"
        )


def check_K(K: np.ndarray, hw: tuple[int, int] | None = None) -> np.ndarray:
    """A 3x3 pinhole intrinsic matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with positive focal lengths and a
    positive principal point; with `hw`, the principal point must also lie in the middle half of the H x W
    image (`check_principal_point`)."""
    a = _float_array("K", K, "3x3 intrinsics")
    if a.shape != (3, 3):
        raise TrackerInputError(f"K: expected 3x3 intrinsics, got shape {a.shape}")
    _finite("K", a)
    if a[0, 0] <= 0 or a[1, 1] <= 0 or a[1, 0] != 0 or not np.allclose(a[2], [0, 0, 1]):
        raise TrackerInputError(
            "K: expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with positive fx, fy and last row 0 0 1"
        )
    if a[0, 2] <= 0 or a[1, 2] <= 0:
        raise TrackerInputError(
            f"K: principal point (cx, cy) = ({a[0, 2]:g}, {a[1, 2]:g}) is zero or negative; it is in pixels "
            "from the image's top-left corner, near the centre (W/2, H/2)"
        )
    if hw is not None:
        check_principal_point(a, hw)
    return a


@dataclass(frozen=True)
class HapticRecord:
    """One step of the hand's sparse haptic signals (J joints, finger-major as the HandSpec orders them).

    Attributes:
        joint_pos: (J,) rad.
        joint_vel: (J,) rad/s.
        contact: (J,) 0/1 fingertip contact, on the joints that carry a contact sensor (0 elsewhere).
        force: (J, 3) N, 3-axis force at the F/T joints (0 elsewhere).
        ft_available: (J,) 1 where an F/T reading is present this step.
    """

    joint_pos: np.ndarray
    joint_vel: np.ndarray
    contact: np.ndarray
    force: np.ndarray
    ft_available: np.ndarray

    def check(self, n_joints: int, ranges: HapticRanges | None = None) -> HapticRecord:
        """Validated float32 copy; raises TrackerInputError naming the field. `ranges`: the physical range
        of each field (`HapticRanges.of(hand)`); None checks shapes, numbers and 0/1 flags only."""
        shapes = {
            "joint_pos": (n_joints,),
            "joint_vel": (n_joints,),
            "contact": (n_joints,),
            "force": (n_joints, 3),
            "ft_available": (n_joints,),
        }
        out = {}
        for name, shape in shapes.items():
            try:
                a = np.asarray(getattr(self, name))
            except (TypeError, ValueError):
                got = _describe(getattr(self, name))
                msg = f"haptics.{name}: expected an array of shape {shape}, got {got}"
                raise TrackerInputError(msg) from None
            if a.shape != shape:
                raise TrackerInputError(f"haptics.{name}: expected shape {shape}, got {a.shape}")
            if a.dtype.kind not in "biuf":
                raise TrackerInputError(f"haptics.{name}: expected numbers, got dtype {a.dtype}")
            a = a.astype(np.float32)
            _finite(f"haptics.{name}", a)
            out[name] = a
        for name in ("contact", "ft_available"):
            if not np.all((out[name] == 0) | (out[name] == 1)):
                raise TrackerInputError(f"haptics.{name}: expected 0/1 values")
        if ranges is not None:
            ranges.check(out)
        return HapticRecord(**out)

    def as_channels(self) -> np.ndarray:
        """(J, 7) per-joint channels [q, qdot, contact, fx, fy, fz, ft_available] (kinefuse.haptic_layout)."""
        return stack_channels(self.joint_pos, self.joint_vel, self.contact, self.force, self.ft_available)

    @classmethod
    def from_channels(cls, h: np.ndarray) -> HapticRecord:
        """The record of one step's (J, 7) channels, e.g. the newest step h[:, -1] of a haptic window."""
        return cls(h[:, CH_Q], h[:, CH_QDOT], h[:, CH_CONTACT], h[:, CH_FORCE], h[:, CH_FT_AVAILABLE])


@dataclass(frozen=True)
class HapticRanges:
    """The physical range of a hand's haptic record: joint angles within [lower, upper] (rad, the URDF's
    limits widened by JOINT_LIMIT_MARGIN_RAD), |joint speed| <= max_speed (rad/s), |force| <= max_force (N per
    axis). A value outside is a unit mix-up (degrees, mN) or a corrupt message, refused before the tracker
    uses it: a finite but huge value would otherwise overflow the network's normalisation."""

    lower: np.ndarray
    upper: np.ndarray
    max_speed: float = MAX_JOINT_SPEED_RAD_S
    max_force: float = MAX_FORCE_N

    @classmethod
    def of(cls, hand) -> HapticRanges:
        lower = np.asarray(hand.lower, np.float64) - JOINT_LIMIT_MARGIN_RAD
        upper = np.asarray(hand.upper, np.float64) + JOINT_LIMIT_MARGIN_RAD
        return cls(lower, upper)

    def check(self, fields: dict[str, np.ndarray]) -> None:
        """Raise TrackerInputError naming the first field and joint outside its range."""
        q = fields["joint_pos"].astype(np.float64)
        bad = np.nonzero((q < self.lower) | (q > self.upper))[0]
        if bad.size:
            j = int(bad[0])
            hint = " (degrees? pass radians)" if abs(q[j]) > 2 * np.pi else ""
            raise TrackerInputError(
                f"haptics.joint_pos: joint {j} at {q[j]:.4g} rad, outside its limits "
                f"[{self.lower[j]:.3g}, {self.upper[j]:.3g}] rad (the hand's, widened by "
                f"{JOINT_LIMIT_MARGIN_RAD:g}){hint}"
            )
        for name, bound, unit in (
            ("joint_vel", self.max_speed, "rad/s"),
            ("force", self.max_force, "N"),
        ):
            a = np.abs(fields[name].astype(np.float64))
            if np.any(a > bound):
                j = int(np.unravel_index(int(np.argmax(a)), a.shape)[0])
                raise TrackerInputError(
                    f"haptics.{name}: {float(a.max()):.4g} {unit} at joint {j}, beyond the physical bound "
                    f"{bound:g} {unit}"
                )


class HapticHistory:
    """The last `tau` haptic steps at the camera rate, oldest first, as the models read them (J, tau, 7).

    Before `tau` steps have arrived the first one is repeated (as the training data is padded). A missing
    step, or a record older than `stale_after_s`, is replaced by zeros with `ft_available = 0`, with a
    `HapticStreamWarning` (the paper's sensor-failure case).
    """

    def __init__(
        self, n_joints: int, tau: int = TAU, stale_after_s: float = 0.1, ranges: HapticRanges | None = None
    ) -> None:
        self.n_joints, self.tau, self.stale_after_s = n_joints, tau, stale_after_s
        self.ranges = ranges
        self._steps: deque[np.ndarray] = deque(maxlen=tau)

    def reset(self) -> None:
        self._steps.clear()

    def push(self, record: HapticRecord | None, age_s: float = 0.0) -> np.ndarray:
        """Add this step's record (None = nothing arrived) and return the (J, tau, 7) window."""
        if record is not None and age_s <= self.stale_after_s:
            step = record.check(self.n_joints, self.ranges).as_channels()
        else:
            why = "no haptic record" if record is None else f"haptic record {age_s:.3f} s old"
            warnings.warn(
                f"{why}: using zeros with ft_available = 0 (sensor failure)", HapticStreamWarning, 2
            )
            step = np.zeros((self.n_joints, N_CHANNELS), np.float32)
        if not self._steps:
            self._steps.extend([step] * self.tau)
        else:
            self._steps.append(step)
        return np.stack(list(self._steps), axis=1)


class TimestampCheck:
    """Timestamps (s) must be finite numbers, strictly increasing.

    `check` validates without advancing the clock and `commit` advances it, so that a frame refused for any
    reason does not consume its timestamp; calling the object does both.
    """

    def __init__(self) -> None:
        self.last: float | None = None

    def reset(self) -> None:
        self.last = None

    def check(self, timestamp: float) -> float:
        t = check_seconds("timestamp", timestamp)
        if self.last is not None and t <= self.last:
            raise TrackerInputError(f"timestamp: {t:.6f} s is not after the previous {self.last:.6f} s")
        return t

    def commit(self, t: float) -> None:
        self.last = float(t)

    def __call__(self, timestamp: float) -> float:
        t = self.check(timestamp)
        self.commit(t)
        return t
