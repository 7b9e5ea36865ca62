"""Physical occluders: static primitives (box, cylinder, sphere) between the camera and the tool.

They are visual only for physics (contype = conaffinity = 0, no joint: fixed in the world), so they never push
the hand or the tool, but they are real scene geometry for RGB, depth and segmentation. Each occluder has a
size level in [0, 1] (the paper's "objects of increasing size"): the characteristic radius grows linearly from
OCCLUDER_RADIUS_RANGE_M[0] to [1] with it. The description is a JSON-able list of dicts (`describe`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from kinefuse.errors import InputError
from kinefuse.geometry.rot3 import matrix_to_quat_wxyz, quat_wxyz_from_z_to
from kinefuse.sim import constants as C

KINDS = ("box", "cylinder", "sphere")
# MuJoCo geom options of every occluder: seen by the camera, never touching the hand or the tool, massless
VISUAL_ONLY = dict(contype=0, conaffinity=0, group=C.GROUP_OCCLUDER, mass=0.0, density=0.0)
OCCLUDER_RADIUS_RANGE_M = (0.008, 0.04)  # (m) characteristic half-size at size level 0 and 1
OCCLUDER_COUNT_RANGE = (1, 2)  # occluders per occluded episode (inclusive)
OCCLUDER_DEPTH_FRACTION = (0.45, 0.75)  # position along the camera -> tool segment (0 = camera, 1 = tool)
OCCLUDER_LATERAL_SPREAD = 1.2  # lateral offset from the ray, in units of the occluder radius (uniform disc)


@dataclass(frozen=True)
class Occluder:
    """One static occluder in the world frame.

    Attributes:
        kind: "box", "cylinder" or "sphere".
        size_level: in [0, 1]; radius_m grows with it.
        size_m: MuJoCo geom size, m (box: 3 half-sizes; cylinder: radius, half-length; sphere: radius).
        pos_world_m: (3,) centre, m.
        quat_wxyz: (4,) orientation, w first.
        rgba: (4,) colour in [0, 1].
    """

    kind: str
    size_level: float
    size_m: tuple[float, ...]
    pos_world_m: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    rgba: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InputError(f"occluder kind: must be one of {KINDS}, got {self.kind!r}")
        n_size = {"box": 3, "cylinder": 2, "sphere": 1}[self.kind]
        vals = np.asarray(self.size_m, dtype=np.float64)
        if vals.shape != (n_size,) or not np.all(np.isfinite(vals)) or np.any(vals <= 0):
            raise InputError(
                f"occluder size_m: {self.kind} needs {n_size} positive sizes, got {self.size_m!r}"
            )
        for name, n in (("pos_world_m", 3), ("quat_wxyz", 4), ("rgba", 4)):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != (n,) or not np.all(np.isfinite(arr)):
                raise InputError(f"occluder {name}: expected {n} finite numbers, got {getattr(self, name)!r}")

    def to_dict(self) -> dict:
        """JSON-able description."""
        return {
            "kind": self.kind,
            "size_level": float(self.size_level),
            "size_m": [float(v) for v in self.size_m],
            "pos_world_m": [float(v) for v in self.pos_world_m],
            "quat_wxyz": [float(v) for v in self.quat_wxyz],
            "rgba": [float(v) for v in self.rgba],
        }


def describe(occluders: list[Occluder]) -> list[dict]:
    """JSON-able description of a list of occluders."""
    return [o.to_dict() for o in occluders]


def sample_occluders(
    rng: np.random.Generator, cam_pos_world_m: np.ndarray, target_world_m: np.ndarray
) -> list[Occluder]:
    """Random occluders between a camera and a target point (the tool's initial centre).

    Args:
        rng: numpy Generator (same state -> same occluders).
        cam_pos_world_m: (3,) camera position, m.
        target_world_m: (3,) point to occlude, m.

    Returns:
        1-2 occluders, each at a fraction OCCLUDER_DEPTH_FRACTION of the way from the camera to the target,
        offset sideways by up to OCCLUDER_LATERAL_SPREAD radii, size level uniform in [0, 1].
    """
    cam = np.asarray(cam_pos_world_m, dtype=np.float64)
    tgt = np.asarray(target_world_m, dtype=np.float64)
    ray = tgt - cam
    dist = float(np.linalg.norm(ray))
    if not np.isfinite(dist) or dist < 0.05:
        raise InputError(f"occluders: camera and target must be >= 5 cm apart, got {dist:.3f} m")
    ray /= dist
    e1 = np.cross(ray, [0.0, 0.0, 1.0] if abs(ray[2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(ray, e1)
    n = int(rng.integers(OCCLUDER_COUNT_RANGE[0], OCCLUDER_COUNT_RANGE[1] + 1))
    out = []
    for _ in range(n):
        kind = KINDS[int(rng.integers(len(KINDS)))]
        level = float(rng.random())
        r = OCCLUDER_RADIUS_RANGE_M[0] + level * (OCCLUDER_RADIUS_RANGE_M[1] - OCCLUDER_RADIUS_RANGE_M[0])
        frac = float(rng.uniform(*OCCLUDER_DEPTH_FRACTION))
        rho = OCCLUDER_LATERAL_SPREAD * r * np.sqrt(rng.random())
        phi = rng.uniform(0.0, 2.0 * np.pi)
        pos = cam + frac * dist * ray + rho * (np.cos(phi) * e1 + np.sin(phi) * e2)
        # keep the occluder's far side at least 3 cm in front of the target (clear of the hand and tool)
        max_along = dist - 0.03 - r
        along = float(np.dot(pos - cam, ray))
        if along > max_along:
            pos = pos + (max_along - along) * ray
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        quat = quat_wxyz_from_z_to(direction)
        if kind == "box":
            size = tuple(float(v) for v in r * rng.uniform(0.5, 1.0, size=3))
        elif kind == "cylinder":
            size = (float(r * rng.uniform(0.4, 0.8)), float(r * rng.uniform(0.8, 1.5)))
        else:
            size = (float(r),)
        grey = rng.uniform(0.15, 0.85)
        rgba = tuple(float(v) for v in np.clip(grey + rng.normal(0.0, 0.12, size=3), 0.0, 1.0)) + (1.0,)
        out.append(
            Occluder(kind, level, size, tuple(float(v) for v in pos), tuple(float(v) for v in quat), rgba)
        )
    return out


def add_occluders(spec, occluders: list[Occluder]) -> None:
    """Add static, non-colliding occluder geoms (group GROUP_OCCLUDER) to the world body of `spec`."""
    import mujoco

    types = {
        "box": mujoco.mjtGeom.mjGEOM_BOX,
        "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
        "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    }
    for i, o in enumerate(occluders):
        size = list(o.size_m) + [0.0] * (3 - len(o.size_m))
        spec.worldbody.add_geom(
            name=f"{C.OCCLUDER_PREFIX}{i}",
            type=types[o.kind],
            size=size,
            pos=list(o.pos_world_m),
            quat=list(o.quat_wxyz),
            rgba=list(o.rgba),
            **VISUAL_ONLY,
        )


# ---- hidden windows: a moving occluder ---------------------------------------------------------------------
# occluders="windows": no static primitive, one box on a mocap body (visual only) that slides onto the
# camera -> tool ray, follows it while most of the tool is hidden, and slides away: 1-2 such windows per
# episode at seeded times. Times are in seconds (frames = round(s * fps)).
WINDOW_COUNT_RANGE = (1, 2)  # windows per episode (inclusive; 2 only where both fit)
WINDOW_HOLD_S = (1.0, 1.7)  # (s) the occluder stays on the ray this long (the tool is hidden a little longer)
WINDOW_SLIDE_S = 0.3  # (s) the slide from out of view onto the ray, and back
WINDOW_FIRST_S = 0.67  # (s) no window starts before this (the tracker first sees the tool: 20 frames)
WINDOW_GAP_S = 0.67  # (s) at least this long between two windows, and after the last one
WINDOW_DEPTH_FRACTION = OCCLUDER_DEPTH_FRACTION  # along the camera -> tool segment, as the static ones
WINDOW_MARGIN_M = (0.012, 0.02)  # (m) the box covers the tool's silhouette plus this, at the tool's depth
WINDOW_THICKNESS_M = 0.004  # (m) half-thickness of the box along the ray
WINDOW_CLEARANCE_M = 0.03  # (m) its far side stays at least this far in front of the tool's centre
WINDOW_OCCLUDER = f"{C.OCCLUDER_PREFIX}window"  # name of its body and geom


def _min_jerk(tau: float) -> float:
    tau = min(max(tau, 0.0), 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)


def _frames(seconds: float, fps: float) -> int:
    return max(1, int(round(seconds * fps)))


def window_schedule(rng: np.random.Generator, frames: int, fps: float) -> list[dict]:
    """Seeded times of the hidden windows of one episode of `frames` frames at `fps` Hz.

    Each window is a dict of frame indices: `enter` (the slide onto the ray starts), `cover` (the occluder is
    on the ray), `uncover` (it leaves the ray; exclusive end of the hold), `exit` (out of view again), plus
    the slide directions `phi_in`, `phi_out` (rad, in the plane across the ray). The first `enter` is at or
    after WINDOW_FIRST_S, windows are WINDOW_GAP_S apart and the last `exit` WINDOW_GAP_S before the end; 2
    windows only where both fit (else 1, its hold shortened to what fits but not below WINDOW_HOLD_S[0]), none
    in an episode too short for that. The draws are always the same number: count, 2 hold lengths, 3
    spacings, 4 angles.
    """
    n_slide = _frames(WINDOW_SLIDE_S, fps)
    first, gap = _frames(WINDOW_FIRST_S, fps), _frames(WINDOW_GAP_S, fps)
    n = int(rng.integers(WINDOW_COUNT_RANGE[0], WINDOW_COUNT_RANGE[1] + 1))
    holds = [_frames(float(h), fps) for h in rng.uniform(*WINDOW_HOLD_S, size=2)]
    spacing = rng.random(3)
    phis = rng.uniform(0.0, 2.0 * np.pi, size=4)
    while n > 0:
        busy = first + sum(holds[:n]) + n * 2 * n_slide + n * gap
        if busy <= frames:
            break
        if n == 1:  # one window, shortened to what fits (not below the shortest hold)
            holds[0] = max(0, holds[0] - (busy - frames))
            if holds[0] < _frames(WINDOW_HOLD_S[0], fps):
                return []
            break
        n -= 1
    slack = frames - (first + sum(holds[:n]) + n * 2 * n_slide + n * gap)
    w = spacing[: n + 1] / spacing[: n + 1].sum()  # the slack spread before, between and after the windows
    out, k = [], first
    for i in range(n):
        k += int(np.floor(w[i] * slack))
        enter, cover = k, k + n_slide
        uncover = cover + holds[i]
        out.append(
            {
                "enter": enter,
                "cover": cover,
                "uncover": uncover,
                "exit": uncover + n_slide,
                "phi_in": float(phis[2 * i]),
                "phi_out": float(phis[2 * i + 1]),
            }
        )
        k = uncover + n_slide + gap
    return out


@dataclass(frozen=True)
class WindowOccluder:
    """The moving occluder of occluders="windows": a thin box on a mocap body, visual only.

    Attributes:
        size_m: (3,) box half-sizes: along the tool's projected axis, across it, along the ray (m).
        depth_fraction: its place along the camera -> tool segment (0 camera, 1 tool).
        rgba: colour.
        windows: `window_schedule` of the episode.
        slide_frames: frames of each slide.
        fps: camera rate, Hz.
        park_m: (m) its distance from the ray when out of view (more than the image diagonal at its depth
            plus its own half-diagonal).
        start_pos_world_m, start_quat_wxyz: its pose before the first window (parked, for the tool's start
            pose): where the scene builds it.
    """

    size_m: tuple[float, float, float]
    depth_fraction: float
    rgba: tuple[float, float, float, float]
    windows: tuple[dict, ...]
    slide_frames: int
    fps: float
    park_m: float
    start_pos_world_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    def coverage(self, k: int) -> tuple[float, float]:
        """(s, phi) at frame k: s = 1 on the ray, 0 out of view (min-jerk slides between); phi the slide
        direction of the window it belongs to (the next one's while parked)."""
        for w in self.windows:
            if k < w["enter"]:
                return 0.0, w["phi_in"]
            if k < w["cover"]:
                return _min_jerk((k - w["enter"]) / self.slide_frames), w["phi_in"]
            if k < w["uncover"]:
                return 1.0, w["phi_in"]
            if k < w["exit"]:
                return 1.0 - _min_jerk((k - w["uncover"] + 1) / self.slide_frames), w["phi_out"]
        return 0.0, self.windows[-1]["phi_out"] if self.windows else 0.0

    def pose(
        self, k: int, cam_world_m: np.ndarray, tool_pos_world_m: np.ndarray, tool_axis_world: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(pos (3,), quat_wxyz (4,)) of the box at frame k for the tool's current centre and long axis: on
        the camera -> tool ray at depth_fraction of the way (its far side WINDOW_CLEARANCE_M in front of the
        tool), its long side along the tool's axis as the camera sees it, shifted (1 - s) * park_m across the
        ray in the window's slide direction."""
        cam = np.asarray(cam_world_m, dtype=np.float64)
        ray = np.asarray(tool_pos_world_m, dtype=np.float64) - cam
        dist = float(np.linalg.norm(ray))
        ray = ray / dist
        a = np.asarray(tool_axis_world, dtype=np.float64)
        a = a - np.dot(a, ray) * ray
        if np.linalg.norm(a) < 1e-6:  # the tool points at the camera: any direction across the ray
            a = np.cross(ray, [0.0, 0.0, 1.0] if abs(ray[2]) < 0.9 else [1.0, 0.0, 0.0])
        a = a / np.linalg.norm(a)
        b = np.cross(ray, a)
        along = min(self.depth_fraction * dist, dist - WINDOW_CLEARANCE_M - self.size_m[2])
        s, phi = self.coverage(k)
        pos = cam + along * ray + (1.0 - s) * self.park_m * (np.cos(phi) * a + np.sin(phi) * b)
        R = np.stack([a, b, ray], axis=1)
        return pos, np.asarray(matrix_to_quat_wxyz(R), dtype=np.float64)

    def hidden_frames(self) -> int:
        """Frames with the occluder on the ray (the holds), over all windows."""
        return sum(w["uncover"] - w["cover"] for w in self.windows)

    def to_dict(self) -> dict:
        """JSON-able description: the keys of a static occluder (pos_world_m / quat_wxyz: where it is parked
        before the first window, at the tool's start) plus moving = "windows", the schedule and its sizes."""
        return {
            "kind": "box",
            "size_level": 1.0,
            "size_m": [float(v) for v in self.size_m],
            "pos_world_m": [float(v) for v in self.start_pos_world_m],
            "quat_wxyz": [float(v) for v in self.start_quat_wxyz],
            "rgba": [float(v) for v in self.rgba],
            "moving": "windows",
            "depth_fraction": float(self.depth_fraction),
            "slide_frames": int(self.slide_frames),
            "park_m": float(self.park_m),
            "fps": float(self.fps),
            "windows": [dict(w) for w in self.windows],
        }


def sample_window_occluder(
    rng: np.random.Generator,
    cam_pos_world_m: np.ndarray,
    target_world_m: np.ndarray,
    tool_length_m: float,
    tool_radius_m: float,
    frames: int,
    fps: float,
    K: np.ndarray,
    width: int,
    height: int,
    tool_axis_world: np.ndarray,
) -> WindowOccluder:
    """The moving occluder of one episode, sized from the tool's projected size.

    Args:
        rng: numpy Generator (its own stream: the static occluders and everything else keep their draws).
        cam_pos_world_m, target_world_m: (3,) camera and tool start positions, m.
        tool_length_m, tool_radius_m: the tool's length along its axis and largest radius about it, m.
        frames, fps: episode length and camera rate (the schedule).
        K, width, height: intrinsics and image size (how far out of view is).
        tool_axis_world: (3,) the tool's start axis (its parked pose in the description).

    Returns:
        a WindowOccluder whose box, at depth fraction f, covers the tool's silhouette plus a margin m drawn in
        WINDOW_MARGIN_M: half-sizes f (L/2 + m) along the tool and f (r + m) across it, so its image is the
        tool's plus m on every side, scaled to its depth.
    """
    cam = np.asarray(cam_pos_world_m, dtype=np.float64)
    dist = float(np.linalg.norm(np.asarray(target_world_m, dtype=np.float64) - cam))
    if not np.isfinite(dist) or dist < 0.05:
        raise InputError(f"occluders: camera and target must be >= 5 cm apart, got {dist:.3f} m")
    windows = window_schedule(rng, frames, fps)  # drawn first: the episode's generator gives its schedule
    frac = float(rng.uniform(*WINDOW_DEPTH_FRACTION))
    margin = float(rng.uniform(*WINDOW_MARGIN_M))
    grey = rng.uniform(0.15, 0.85)
    rgba = tuple(float(v) for v in np.clip(grey + rng.normal(0.0, 0.12, size=3), 0.0, 1.0)) + (1.0,)
    along = min(frac * dist, dist - WINDOW_CLEARANCE_M - WINDOW_THICKNESS_M)
    f = along / dist
    size = (f * (0.5 * tool_length_m + margin), f * (tool_radius_m + margin), WINDOW_THICKNESS_M)
    Kf = np.asarray(K, dtype=np.float64)
    half_diag = np.hypot(0.5 * width / Kf[0, 0], 0.5 * height / Kf[1, 1])  # tan of the half-diagonal view
    park = 2.0 * half_diag * along * 1.05 + float(np.hypot(size[0], size[1]))
    occ = WindowOccluder(size, frac, rgba, tuple(windows), _frames(WINDOW_SLIDE_S, fps), float(fps), park)
    pos, quat = occ.pose(-1, cam, target_world_m, tool_axis_world)
    return dataclasses.replace(
        occ,
        start_pos_world_m=tuple(float(v) for v in pos),
        start_quat_wxyz=tuple(float(v) for v in quat),
    )


def add_window_occluder(spec, occ: WindowOccluder) -> None:
    """Add the moving occluder to `spec`: a mocap body WINDOW_OCCLUDER at its start pose with one
    non-colliding box geom (group GROUP_OCCLUDER)."""
    import mujoco

    body = spec.worldbody.add_body(
        name=WINDOW_OCCLUDER, mocap=True, pos=list(occ.start_pos_world_m), quat=list(occ.start_quat_wxyz)
    )
    body.add_geom(
        name=WINDOW_OCCLUDER,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(occ.size_m),
        rgba=list(occ.rgba),
        **VISUAL_ONLY,
    )
