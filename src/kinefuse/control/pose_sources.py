"""Pose sources: where the manipulation policy's tool pose comes from. `make_pose_source(spec, occlusion)`.

- "gt": the true pose (the upper bound).
- "noise:CM,DEG": the true pose with a rigid error of exactly CM centimetres (random direction) and DEG
  degrees (random axis) applied in the palm frame. The error is persistent, redrawn at reset and every
  NOISE_HOLD_STEPS steps, because a tracker's error is a slowly varying drift rather than white noise.
- "noise-range:CM,DEG": for training a pose-robust policy: each episode a "noise:" source whose sizes are
  drawn uniformly from [0, CM] and [0, DEG].
- "tracker:CHECKPOINT": a `kinefuse.Tracker` (a run folder or a shipped name such as "kinefuse-cpu") fed the
  rendered wrist-camera RGB-D (the data simulator's depth sensor model) with `occlusion` of the tool's image
  region covered by the evaluation's seeded rectangle, and the hand's haptic stream (F/T with the data
  simulator's noise). It starts from the true pose at reset and then tracks on its own, re-registering when
  its status is "lost" and carrying the estimate with the fingertips between frames (the Tracker's defaults).
- "tracker-open:CHECKPOINT": the same tracker open loop (no recovery, no hand motion), as in the sequential
  benchmark and the paper's Table II protocol (`kinefuse experiment --with-manipulation` uses it).

Every source returns a 4x4 tool pose in the palm frame.
"""

from __future__ import annotations

import math

import numpy as np

from kinefuse.errors import InputError
from kinefuse.geometry.rot3 import rotvec_to_matrix

TRACKER_KINDS = ("tracker", "tracker-open")  # spec kinds (before the ":") of a TrackerSource
NOISE_HOLD_STEPS = 30  # (control steps, 1 s) how long one drawn noise offset lasts


class PoseSource:
    """Base: `reset(env, seed)` at each episode start, `estimate(env) -> T_palm_tool` after each step."""

    spec = "?"

    def reset(self, env, seed: int) -> None:
        pass

    def estimate(self, env) -> np.ndarray:
        raise NotImplementedError

    def close(self) -> None:
        pass


class GroundTruth(PoseSource):
    spec = "gt"

    def estimate(self, env) -> np.ndarray:
        return env.T_palm_tool()


class Noisy(PoseSource):
    """The true pose with a persistent rigid error of fixed size (module docstring)."""

    def __init__(self, cm: float, deg: float):
        for name, v in (("CM", cm), ("DEG", deg)):
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"pose source noise: {name} must be a finite number >= 0, got {v}")
        self.cm, self.deg = float(cm), float(deg)
        self.spec = f"noise:{self.cm:g},{self.deg:g}"
        self._rng = np.random.default_rng(0)
        self._n = 0

    def _draw(self) -> None:
        d = self._rng.normal(size=3)
        a = self._rng.normal(size=3)
        self._dp = 0.01 * self.cm * d / np.linalg.norm(d)
        self._R = rotvec_to_matrix(a / np.linalg.norm(a) * math.radians(self.deg))

    def _sizes(self) -> None:
        """Set the episode's error sizes (fixed here; drawn in NoisyRange)."""

    def reset(self, env, seed: int) -> None:
        self._rng = np.random.default_rng(seed)
        self._sizes()
        self._n = 0
        self._draw()

    def estimate(self, env) -> np.ndarray:
        if self._n and self._n % NOISE_HOLD_STEPS == 0:
            self._draw()
        self._n += 1
        T = env.T_palm_tool()
        out = T.copy()
        out[:3, :3] = self._R @ T[:3, :3]  # rotate about the tool centre
        out[:3, 3] = T[:3, 3] + self._dp
        return out


class NoisyRange(Noisy):
    """Training-time randomisation: each episode a Noisy source whose sizes are drawn uniformly from
    [0, CM] cm and [0, DEG] degrees (module docstring)."""

    def __init__(self, cm: float, deg: float):
        super().__init__(cm, deg)
        self.cm_max, self.deg_max = self.cm, self.deg
        self.spec = f"noise-range:{self.cm_max:g},{self.deg_max:g}"

    def _sizes(self) -> None:
        self.cm = float(self._rng.uniform(0.0, self.cm_max))
        self.deg = float(self._rng.uniform(0.0, self.deg_max))


class TrackerSource(PoseSource):
    """A tracker on the rendered RGB-D and the haptic stream (module docstring)."""

    def __init__(self, checkpoint: str, occlusion: float = 0.0, recovery: bool = True):
        from kinefuse.track.pretrained import pretrained

        self.checkpoint = str(pretrained(checkpoint))  # fails early, naming the checkpoint
        self.occlusion = float(occlusion)
        self.recovery = bool(recovery)
        self.spec = f"{'tracker' if recovery else 'tracker-open'}:{checkpoint}"
        self._tracker = None
        self._K = None

    def _frame(self, env) -> tuple[np.ndarray, np.ndarray]:
        import mujoco

        from kinefuse.data.augment import eval_occlusion_rng, occlude_frame
        from kinefuse.sim.depth import apply_depth_model

        mujoco.mj_forward(env.model, env.data)
        f = env.renderer.render(env.data)
        depth = apply_depth_model(f.depth_m, env.scene.K, self._rng_depth)
        rgb = f.rgb
        if self.occlusion > 0:
            rng = eval_occlusion_rng(self._seed, 0, self._t, self.occlusion)
            rgb, depth, _ = occlude_frame(rgb, depth, f.mask, self.occlusion, rng)
        return rgb, depth

    def _haptics(self, env):
        from kinefuse.track.inputs import HapticRecord

        h = env.reader.read(env.data)
        noise = self._rng_force.normal(0.0, self._ft_sigma, size=h.force_N.shape)
        force = np.where(h.ft_available[:, None] > 0, h.force_N + noise, 0.0)
        return HapticRecord(h.joint_pos, h.joint_vel, h.contact, force, h.ft_available)

    def reset(self, env, seed: int) -> None:
        from kinefuse.sim import constants as C
        from kinefuse.track.config import TrackerConfig
        from kinefuse.track.tracker import Tracker

        K = np.asarray(env.scene.K, dtype=np.float64)
        w, h = env.image_size
        if self._tracker is None:
            diff = tracker_tool_difference(self.checkpoint, env)
            if diff:  # a tracker of another tool would silently track the environment's tool
                raise InputError(f"pose source {self.spec}: {diff}")
        if self._tracker is None or not np.allclose(K, self._K):
            self._tracker = Tracker.from_run(
                self.checkpoint,
                K=K,
                tool=env.tool,
                hand=env.hand,
                image_hw=(h, w),
                # open: the paper's protocol, from the last estimate
                config=TrackerConfig(recovery=self.recovery, hand_motion=self.recovery),
            )
            self._K = K
        self._seed = int(seed)
        self._rng_depth, self._rng_force = (
            np.random.default_rng(s) for s in np.random.SeedSequence(self._seed).spawn(2)
        )
        self._ft_sigma = float(self._rng_force.uniform(*C.FT_NOISE_STD_RANGE_N))
        self._t = 0  # frames tracked; the env's first estimate (at reset) tracks frame 0
        T_cam_palm = env.T_cam_palm()
        self._T_palm_cam = np.linalg.inv(T_cam_palm)
        # the episode's hand-eye transform: the status's hand and contact rules, recovery's fingertip priors
        self._tracker.reset(T_cam_palm @ env.T_palm_tool(), T_cam_palm=T_cam_palm)

    def estimate(self, env) -> np.ndarray:
        out = self._tracker.update(*self._frame(env), self._haptics(env), self._t / env.control_hz)
        self._t += 1
        return self._T_palm_cam @ out.T_cam_obj


def tracker_tool_difference(checkpoint, env) -> str | None:
    """How the environment's tool differs from a tracker checkpoint's (one line); None when the same, or
    when the checkpoint was trained on several tools (meant for any tool).
    By record (`kinefuse.objects.tool_difference`) where the environment has one, else (a Tool object made
    by the caller) by the mesh in the object frame and the symmetry."""
    from kinefuse.models.checkpoint import load_config
    from kinefuse.objects.record import (
        config_tool_record,
        is_tool_family,
        mesh_digest,
        record_signature,
        tool_from_record,
        unseen_tool,
    )

    config = load_config(checkpoint)
    if is_tool_family(config):  # trained on several tools: meant for any tool, seen or not
        return None
    trained = config_tool_record(config)
    if env.tool_record is not None:
        return unseen_tool(config, env.tool_record)
    tool = tool_from_record(trained, f"{checkpoint}/config.json")
    if mesh_digest(tool) == mesh_digest(env.tool) and tool.symmetry == env.tool.symmetry:
        return None
    return (
        f"tool {env.tool.name!r} is not the tool the model was trained on "
        f"({record_signature(trained)['name']!r}): another mesh or symmetry"
    )


def tracker_records(spec) -> tuple[dict | str, dict | str | None] | None:
    """(tool record, hand record) of the checkpoint of a "tracker:CHECKPOINT" or "tracker-open:CHECKPOINT"
    spec (its config.json; a bare name for older ones), or None for any other spec."""
    if isinstance(spec, TrackerSource):
        checkpoint = spec.checkpoint
    elif isinstance(spec, str) and spec.partition(":")[0] in TRACKER_KINDS and spec.partition(":")[2]:
        from kinefuse.track.pretrained import pretrained

        checkpoint = pretrained(spec.partition(":")[2])
    else:
        return None
    from kinefuse.models.checkpoint import load_config
    from kinefuse.objects.record import config_tool_record

    config = load_config(checkpoint)
    return config_tool_record(config), config.get("hand")


def make_pose_source(spec, occlusion: float = 0.0) -> PoseSource:
    """A PoseSource from a spec string "gt" | "noise:CM,DEG" | "tracker:CHECKPOINT" (or pass one through)."""
    if isinstance(spec, PoseSource):
        return spec
    if not isinstance(occlusion, int | float) or not (0.0 <= occlusion < 1.0):
        raise InputError(f"occlusion: must be in [0, 1), got {occlusion!r}")
    if not isinstance(spec, str):
        raise InputError(f"pose source: expected gt, noise:CM,DEG or tracker:CHECKPOINT, got {spec!r}")
    kind, _, arg = spec.partition(":")
    if kind == "gt" and not arg:
        return GroundTruth()
    if kind in ("noise", "noise-range"):
        parts = arg.split(",")
        try:
            cm, deg = (float(p) for p in parts)
        except ValueError:
            raise InputError(f"pose source {spec!r}: expected {kind}:CM,DEG, e.g. {kind}:1,10") from None
        return Noisy(cm, deg) if kind == "noise" else NoisyRange(cm, deg)
    if kind in TRACKER_KINDS and arg:
        return TrackerSource(arg, occlusion, recovery=kind == "tracker")
    raise InputError(
        f"pose source {spec!r}: expected gt, noise:CM,DEG, noise-range:CM,DEG, tracker:CHECKPOINT or "
        "tracker-open:CHECKPOINT"
    )
