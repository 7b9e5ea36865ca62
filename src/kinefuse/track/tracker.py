"""`kinefuse.Tracker`: the streaming API a robot program calls at camera rate.

    tracker = Tracker.from_run("runs/kinefuse", K=K, T_cam_palm=T_cam_palm)  # or Tracker(model, tool, ...)
    tracker.reset(T_cam_obj_initial)     # or tracker.reset(None): register the pose from the next frame
    out = tracker.update(rgb, depth_m, HapticRecord(...), timestamp_s)
    out.T_cam_obj, out.score, out.status, out.iterations, out.timings_ms

    # the options in one value (`kinefuse.track.config.TrackerConfig`), e.g. the paper's open-loop protocol
    paper = Tracker.from_run("runs/kinefuse", K=K, config=TrackerConfig(recovery=False, hand_motion=False))

Every update is scored (`kinefuse.track.confidence`): `score` in [0, 1] estimates the probability that the
estimate is within 2 cm and 20 deg (long axis) of the truth, and `status` is "ok", "uncertain" or "lost" by
the thresholds calibrated for the checkpoint (its tracking.json). `reset(None)` registers the first pose from
the next frame (`kinefuse.track.register`: hypotheses around the fingertips, refined and scored); with
`TrackerConfig.recovery` (the default) a suspect update (score below the "lost" threshold, off the hand, or
reported "lost") re-registers from the same frame, seeded with the last "ok" pose. With
`TrackerConfig.hand_motion` (the default) each update starts from the estimate carried by the fingertips'
rigid motion since the last one (the grasp holds the tool), which keeps a hidden tool closer than the last
estimate does. Where the tracker knows
the hand (T_cam_palm and a haptic record) and the calibration has a divergence model, the status reads the
estimate against the fingertips too (`kinefuse.track.handcheck`): "lost" is then a likely divergence
(`kinefuse.track.confidence.DivergedModel`) or the hand's contradiction. One object decides the status and
whether an update is suspect: `kinefuse.track.status.StatusJudge` (`Tracker.judge`).
Every step goes through `kinefuse.track.step.refine_step`, as the evaluation's (`kinefuse evaluate --mode
sequential` tracks with this class, open loop by default: the paper's protocol).

Every input is validated (`kinefuse.track.inputs`); a bad one raises `TrackerInputError` naming it, before any
state changes (a refused frame does not consume its timestamp, so the corrected frame can be sent). A haptic
stream that stops degrades to zeros with ft_available = 0 and a warning. The tracker never returns a NaN pose:
if a refinement produces a non-finite or implausible pose it keeps the previous estimate, reports the update
with score 0 ("lost", or "uncertain" where the hand rule applies and the hand still holds the estimate)
and says why in `TrackResult.note`.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kinefuse.data.touch import touch_of
from kinefuse.track.confidence import FEATURES, LOST_POS_CM
from kinefuse.track.inputs import (
    MIN_TRACK_DEPTH_M,
    HapticHistory,
    HapticRanges,
    HapticRecord,
    TimestampCheck,
    TrackerInputError,
    check_depth,
    check_image_hw,
    check_iterations,
    check_K,
    check_pose,
    check_pose_in_front,
    check_principal_point,
    check_range,
    check_rgb,
    check_seconds,
)
from kinefuse.track.step import refine_step

PAPER_ITERATIONS = 2  # refinement passes per update of the paper's protocol (an uncalibrated tracker's)
# After a recovery that did not find the tool, re-register only every this many lost frames (a registration
# costs ~25-70 updates' time; a tool out of view would otherwise make every frame a registration).
RECOVERY_EVERY = 5
# A recovery may not move the estimate farther from the last "ok" pose than the lost tolerance plus what the
# tool can have moved in the hand since (wrist camera: the camera frame is the palm's): the score, the best of
# a registration's many hypotheses, is fooled by poses that cover the visible part of an occluded tool.
RECOVERY_GATE_CM = LOST_POS_CM  # (cm)
RECOVERY_GATE_CM_S = 7.0  # (cm/s) the fastest in-hand tool motion in the validation episodes: 6.6 cm/s
# Without a wrist camera's T_cam_palm (no recovery gate, no hand to check against), a recovered pose seen on
# less than this share of its silhouette (the `vis` feature) is "unconfirmed": at most "uncertain" until an
# update sees this much of the tool. A registration onto a frame where the tool is not visible finds
# look-alikes (a finger, an edge) that the score, fitted on tools in view, rates ~0.9; the crops cannot tell
# them from a heavily occluded tool (vis 0.03-0.15 for both), which such recoveries do find.
RECOVERY_MIN_VIS = 0.25
BF16_MIN_DIM = (
    256  # bf16 autocast pays off on CPU from this token width on (bench track: paper 2.2x, cpu none)
)


def _check_palm(T_cam_palm) -> np.ndarray:
    """A hand-eye transform: a valid pose (check_pose) within the tracker's range of the camera."""
    T = check_pose("T_cam_palm", T_cam_palm).copy()
    check_range("T_cam_palm", T)
    return T


def hand_motion(tips_before: np.ndarray, tips_now: np.ndarray) -> np.ndarray:
    """The rigid motion (4x4, camera frame) that best takes the fingertips `tips_before` (K,3) to `tips_now`:
    where a tool the grasp holds has moved meanwhile (`TrackerConfig(hand_motion=True)`). On the validation
    episodes it carries the long axis 40 frames with half the error of holding the estimate still
    (docs/tracking.md, "Carried by the hand")."""
    from kinefuse.geometry.rot3 import rigid_fit

    R, t, _ = rigid_fit(tips_before, tips_now)
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, t
    return M


@dataclass
class TrackResult:
    """One update's output.

    Attributes:
        T_cam_obj: 4x4 float64 estimate after the last iteration.
        iterations: the pose after each refinement iteration (`Tracker.iterations` of them).
        timings_ms: wall time of the update and its parts (ms; "register" when this update registered).
        status: "ok", "uncertain" or "lost" (`kinefuse.track.confidence`).
        attention: per-head [visual, haptic] shares of the translation and rotation heads (when requested).
        score: confidence in [0, 1] (the calibrated probability that the estimate is within the lost
            tolerance), from the crops of the last refinement pass.
        note: "" or what else happened: "registered", "recovered", "recovery failed", or why the previous
            estimate was kept (a diverged refinement).
    """

    T_cam_obj: np.ndarray
    iterations: list[np.ndarray]
    timings_ms: dict[str, float]
    status: str = "ok"
    attention: dict | None = field(default=None)
    score: float = 1.0
    note: str = ""


class Tracker:
    """Stateful render-and-compare tracker with sparse haptics.

    Args:
        model: a trained `kinefuse.models.Refiner`.
        tool: the `kinefuse.objects.Tool` being tracked (or a built-in name or a mesh file: `resolve_tool`).
        hand: the `kinefuse.hand.HandSpec` whose joints the haptic records list (None: our hand).
        K: 3x3 camera intrinsics (px) of the colour image (depth aligned to it); the principal point must lie
            inside the image.
        image_hw: (H, W) of the images; None = taken from the first frame (every later frame must match).
        T_cam_palm: the palm in the camera frame (4x4, m; a wrist camera's hand-eye calibration); needed by
            `reset(None)` (the fingertip prior of the registration), used by recovery and the status's hand
            checks where given.
        calibration: a `kinefuse.track.confidence.Calibration`, or a run folder to read its tracking.json
            from; None = the documented default (with a CalibrationWarning). `from_run` reads the run's.
        config: the `kinefuse.track.config.TrackerConfig` (iterations, recovery, hand motion, contact step,
            bf16, runtime, ...); None = the calibration's (the options it was fitted for, tracking.json's
            "tracker"), else the defaults. `Tracker.config` is the one in use.
        **options: TrackerConfig fields as keywords (`Tracker(..., recovery=False)`), put over `config`:
            the former signature, accepted for one release with a DeprecationWarning.
    """

    def __init__(
        self,
        model,
        tool,
        hand=None,
        K=None,
        image_hw=None,
        *,
        T_cam_palm: np.ndarray | None = None,
        calibration=None,
        config=None,
        **options,
    ):
        from kinefuse.hand import load_hand
        from kinefuse.objects import resolve_tool
        from kinefuse.track.config import TrackerConfig, config_of

        if options:
            known = {f for f in TrackerConfig.__dataclass_fields__}
            unknown = sorted(set(options) - known)
            if unknown:
                raise TypeError(f"Tracker() got unexpected keyword argument(s) {', '.join(unknown)}")
            warnings.warn(
                f"Tracker({', '.join(f'{k}=...' for k in options)}): pass config=TrackerConfig(...) instead "
                "(the option keywords go in the next release)",
                DeprecationWarning,
                stacklevel=2,
            )
        if K is None:
            raise TrackerInputError("K: camera intrinsics are required")
        if config is not None or options:
            config = config_of(config, options)  # checked before the work below (a model copy, an export)
        from kinefuse.track.confidence import Calibration, SignalTap, load_calibration

        if not isinstance(calibration, Calibration):
            calibration = load_calibration(calibration)
        if config is None:
            config = calibration.tracker if calibration.tracker is not None else TrackerConfig()
        self.config = config
        if config.fold_batchnorm:
            self.model = model.inference_copy()  # the caller's model is left as it is
        else:
            import copy

            self.model = copy.deepcopy(model).eval()
        self.zero_modalities = config.zero_modalities
        self.tool = resolve_tool(tool) if isinstance(tool, str) else tool  # a built-in name or a mesh file
        self.hand = hand if hand is not None else load_hand()
        self.image_hw = None if image_hw is None else check_image_hw(image_hw)
        self.K = check_K(K, self.image_hw)
        bf16 = config.bf16
        if bf16 is None:
            from kinefuse.models.precision import cpu_has_bf16

            on_cuda = next(model.parameters()).is_cuda
            bf16 = on_cuda or (cpu_has_bf16() and model.cfg.dim >= BF16_MIN_DIM)
        self.bf16 = bool(bf16)
        if model.uses_haptics and model.cfg.n_joints != self.hand.n_joints:
            raise TrackerInputError(
                f"hand: {self.hand.n_joints} joints, the model was trained for {model.cfg.n_joints}"
            )
        self.runtime = self._runtime(config.runtime, config.fold_batchnorm)  # after the checks: ~2 s export
        if self.runtime == "onnx":
            from kinefuse.models.runtime import onnx_copy

            self.model = onnx_copy(self.model)
        self.haptic_ranges = HapticRanges.of(self.hand)
        self.history = HapticHistory(self.hand.n_joints, tau=model.cfg.tau, ranges=self.haptic_ranges)
        # a model with touch channels reads each fingertip against the tool's surface at its hypothesis
        self._tool_surface = self.tool.surface if model.cfg.touch else None
        self._touch = None  # this update's kinefuse.data.touch.Touch
        self.clock = TimestampCheck()
        self.T: np.ndarray | None = None
        self._last_haptic_t: float | None = None
        self.calibration = calibration  # and the status's judge and hand checks with it (the setter)
        self.iterations = self._iterations(config.iterations)
        self.tap = SignalTap(self.model)
        self.T_cam_palm = None if T_cam_palm is None else _check_palm(T_cam_palm)
        self.recovery = config.recovery
        self.hand_motion = config.hand_motion
        self.contact_step = config.contact_step
        self._tips = None  # the last update's fingertips in the camera frame (K,3); None: not known
        self._register_next = False
        self._last_ok: np.ndarray | None = None
        self._last_ok_t: float | None = None
        self._lost_since_try = 0
        self._unconfirmed = False  # a recovery without the hand that has not yet seen the tool (`_seen`)
        self._features = None  # the crop features of the last update's pose (1,F), None: none
        self._frame = None  # this update's HandFrame (None: the hand is not known)

    @property
    def calibration(self):
        """The `kinefuse.track.confidence.Calibration` of the score and the status (setting it sets the
        status's `judge` and the `handcheck` that read it)."""
        return self._calibration

    @calibration.setter
    def calibration(self, calibration) -> None:
        from kinefuse.track.handcheck import HandCheck
        from kinefuse.track.status import StatusJudge

        self._calibration = calibration
        self.judge = StatusJudge(calibration)  # the one owner of the status (kinefuse.track.status)
        self.handcheck = HandCheck(self.hand, self.tool, calibration)  # the estimate against the hand

    def _runtime(self, runtime: str | None, fold_batchnorm: bool) -> str:
        """The network's runtime: `runtime` checked, or the default (see the class docstring)."""
        from kinefuse.models.runtime import onnx_available

        if runtime not in (None, "onnx", "torch"):
            raise TrackerInputError(f"runtime: expected 'onnx', 'torch' or None, got {runtime!r}")
        on_cpu = not next(self.model.parameters()).is_cuda
        if runtime == "onnx":
            if not onnx_available():
                raise TrackerInputError("runtime 'onnx': needs the onnx and onnxruntime packages")
            if not on_cpu or self.bf16:
                raise TrackerInputError("runtime 'onnx': for a float32 model on the CPU (no bf16, no CUDA)")
            return "onnx"
        if runtime is None and fold_batchnorm and on_cpu and not self.bf16 and onnx_available():
            return "onnx"
        return "torch"

    def _iterations(self, iterations) -> int:
        """The refinement passes per update: `iterations`, else the calibration's, else the paper's."""
        from kinefuse.track.confidence import CalibrationWarning

        fitted = self.calibration.iterations
        if iterations is None:
            return fitted if fitted is not None else PAPER_ITERATIONS
        iterations = check_iterations(iterations)
        if fitted is not None and iterations != fitted:
            warnings.warn(
                f"iterations {iterations}: the tracking confidence ({self.calibration.source}) was "
                f"calibrated for {fitted} refinement passes per update; its score and status may be off "
                f"(calibrate with kinefuse calibrate --iterations {iterations})",
                CalibrationWarning,
                stacklevel=3,
            )
        return iterations

    @classmethod
    def from_run(cls, run: str | Path, K, tool=None, hand=None, config=None, **kw) -> Tracker:
        """Build from a run folder of `kinefuse train` or a shipped checkpoint's name ("kinefuse-cpu").

        `config`: the `TrackerConfig`; None = the one stored with the run's calibration (its tracking.json's
        "tracker"), else the defaults. `kw`: the other arguments of `Tracker` (T_cam_palm, image_hw,
        calibration: default the run's tracking.json).

        The tool defaults to the one the model was trained on (config.json's "tool_record": a mesh file is
        loaded from its recorded path and refused if its sha256 changed; a `tool` given here is used as it
        is, e.g. a new mesh for a model trained on another), the hand to the one recorded in its
        config.json (our hand for checkpoints without a hand signature). A model that reads haptics refuses a
        `hand` whose signature (`kinefuse.hand.signature`: joints, sensing layout, finger-pair features, URDF)
        differs from the one it was trained on, with a one-line TrackerInputError naming the difference.
        """
        from kinefuse.hand import hand_from_record, hand_signature, record_signature, signature_difference
        from kinefuse.models.checkpoint import load_run
        from kinefuse.objects import config_tool
        from kinefuse.track.pretrained import pretrained

        run_dir = pretrained(str(run))
        model, run_config = load_run(run_dir)
        kw.setdefault("calibration", run_dir)
        record = run_config.get("hand")
        if hand is None:
            hand = hand_from_record(record, f"{run_dir}/config.json")
        elif model.uses_haptics:
            diff = signature_difference(record_signature(record), hand_signature(hand))
            if diff is not None:
                raise TrackerInputError(f"hand: {diff}")
        if tool is None:  # the run's tool: its record (a mesh file, checked against its digest) or a built-in
            tool = config_tool(run_config, f"{run_dir}/config.json")
        return cls(model, tool, hand, K, config=config, **kw)

    def reset(self, T_cam_obj: np.ndarray | None, T_cam_palm: np.ndarray | None = None) -> None:
        """Start a new track at a known pose (4x4, the tool in the camera frame, m; in front of it), or with
        None at the pose registered from the next frame (needs T_cam_palm and that frame's haptic record).
        `T_cam_palm`: the hand-eye transform from now on (a new episode's, a recalibration); None keeps it."""
        # validate both first: a refused reset changes nothing
        palm = None if T_cam_palm is None else _check_palm(T_cam_palm)
        if T_cam_obj is None and palm is None and self.T_cam_palm is None:
            raise TrackerInputError(
                "reset(None): registration needs the hand-eye transform: Tracker(..., T_cam_palm=...)"
            )
        T = None if T_cam_obj is None else check_pose_in_front("T_cam_obj", T_cam_obj).copy()
        if palm is not None:
            self.T_cam_palm = palm
        self.T = T
        self._register_next = T_cam_obj is None
        self._last_ok = None if self.T is None else self.T.copy()
        self._last_ok_t = None  # None: the reset pose, as of the next update
        self._lost_since_try = 0
        self._unconfirmed = False
        self._tips = None
        self.history.reset()
        self.clock.reset()
        self._last_haptic_t = None

    def update(
        self,
        rgb: np.ndarray,
        depth_m: np.ndarray,
        haptics: HapticRecord | None,
        timestamp: float,
        haptics_timestamp: float | None = None,
        return_attention: bool = False,
    ) -> TrackResult:
        """Refine the pose for one camera frame.

        Args:
            rgb: HxWx3 uint8 colour image; depth_m: HxW float depth in metres aligned to it (0 = invalid).
            haptics: this step's HapticRecord, or None when none arrived (sensor failure).
            timestamp: the frame's time (s), strictly increasing.
            haptics_timestamp: when the haptic record was measured (s); a record older than 0.1 s is stale,
                one more than 0.1 s after the frame is refused.
            return_attention: also return the attention shares of the heads.

        Raises:
            TrackerInputError: naming the bad input; nothing of the tracker's state has changed then.
        """
        if self.T is None and not self._register_next:
            raise TrackerInputError("update: call reset(T_cam_obj) first")
        if self.model.cfg.touch and self.T_cam_palm is None:
            raise TrackerInputError(
                "T_cam_palm: this refiner reads each fingertip against its estimate (touch channels) through "
                "the hand-eye transform; pass Tracker(..., T_cam_palm=...) or reset(..., T_cam_palm=...)"
            )
        if self._register_next and haptics is None:
            raise TrackerInputError("haptics: reset(None) registers from the fingertips: this frame has none")
        t0 = time.perf_counter()
        # validate everything first: a refused frame changes nothing (clock, image size, haptic history)
        t = self.clock.check(timestamp)
        rgb = check_rgb(rgb, self.image_hw)
        hw = self.image_hw if self.image_hw is not None else rgb.shape[:2]
        if self.image_hw is None:
            check_principal_point(self.K, hw, source="first frame's image")
        depth_m = check_depth(depth_m, hw)
        if haptics is not None and not isinstance(haptics, HapticRecord):
            raise TrackerInputError(
                "haptics: expected a HapticRecord(joint_pos, joint_vel, contact, force, ft_available) or "
                f"None, got {type(haptics).__name__}"
            )
        age = 0.0
        if haptics_timestamp is not None:
            age = t - check_seconds("haptics_timestamp", haptics_timestamp)
            if age < -self.history.stale_after_s:
                raise TrackerInputError(
                    f"haptics_timestamp: {t - age:.6f} s is {-age:.3f} s after the frame's timestamp "
                    f"{t:.6f} s (another clock?)"
                )
        if haptics is not None:
            haptics = haptics.check(self.hand.n_joints, self.haptic_ranges)
        if self._register_next:
            self._check_prior(haptics)
        snapshot = self._snapshot()
        try:
            return self._update(rgb, depth_m, haptics, t, hw, age, return_attention, t0)
        except BaseException:
            self._restore(snapshot)  # whatever failed, the refused update leaves no state behind
            raise

    def _check_prior(self, haptics: HapticRecord) -> None:
        """reset(None)'s registration prior, the fingertips' centroid through T_cam_palm, must lie in the
        tracker's working range (TrackerInputError naming T_cam_palm otherwise)."""
        from kinefuse.track.handcheck import fingertip_prior

        centre, _ = fingertip_prior(self.hand, haptics.joint_pos, self.T_cam_palm)
        if not (np.all(np.isfinite(centre)) and MIN_TRACK_DEPTH_M <= centre[2]):
            raise TrackerInputError(
                f"T_cam_palm: the fingertips' centroid is at z = {centre[2]:.3f} m, not in front of the "
                f"camera (z >= {MIN_TRACK_DEPTH_M * 1000:g} mm): registration has nothing to look at (a palm "
                "pose in another frame? the camera in the palm frame is its inverse)"
            )

    _STATE = ("T", "image_hw", "_register_next", "_last_ok", "_last_ok_t", "_lost_since_try", "_tips")
    _STATE += ("_features", "_frame", "_last_haptic_t", "_unconfirmed")

    def _snapshot(self) -> dict:
        """The tracker's state an update changes (`_restore` puts it back)."""
        return {
            **{k: getattr(self, k) for k in self._STATE},
            "clock": self.clock.last,
            "steps": list(self.history._steps),
        }

    def _restore(self, snapshot: dict) -> None:
        for k in self._STATE:
            setattr(self, k, snapshot[k])
        self.clock.last = snapshot["clock"]
        self.history._steps.clear()
        self.history._steps.extend(snapshot["steps"])

    def _update(self, rgb, depth_m, haptics, t, hw, age, return_attention, t0) -> TrackResult:
        """The update of a validated frame (`update`)."""
        self.clock.commit(t)
        self.image_hw = tuple(hw)
        window = self.history.push(haptics, age)
        self._touch = touch_of(
            self.model.cfg.touch, self.hand, window, self.T_cam_palm, self._tool_surface, self.tool.radius
        )
        t1 = time.perf_counter()
        parts: dict[str, list[float]] = {}
        t_register = 0.0
        tips = self._fingertips(haptics)  # once per update: the fingertips depend on the joints only
        self._frame = self._hand_frame(haptics, tips)
        t_score = time.perf_counter() - t1
        feats = None  # the crop features of the estimate's last pass (None: a diverged refinement)
        if self._register_next:
            self._register_next = False
            T_new, _, f, note = self._register(rgb, depth_m, window, haptics, seeded=False)
            self.T, feats = T_new, f[None]
            poses = [T_new]
            t_register = time.perf_counter() - t1 - t_score
        else:
            if self.hand_motion and tips is not None and self._tips is not None:
                self.T = self._carried(hand_motion(self._tips, tips) @ self.T)
            T_start = self.T
            step = refine_step(
                self.model,
                rgb,
                depth_m,
                self.K,
                self.T,
                window,
                self.tool,
                iterations=self.iterations,
                autocast=self.bf16,
                zero_modalities=self.zero_modalities,
                timings=parts,
                touch=self._touch,
            )
            poses, note = step.poses, step.note
            feats = None if note else self.tap.features()
            self.T = step.T if note else self._lean_on_touch(T_start, step.T, feats, haptics, tips)
        t_h = time.perf_counter()
        score, diverged, hand = self._assess(self.T[None], feats)  # feats None: score 0
        t_score += time.perf_counter() - t_h
        t2 = time.perf_counter()
        judge = self.judge
        status, suspect = judge.verdict(score, hand, diverged)
        if suspect and self.recovery and note != "registered":
            if self._lost_since_try % RECOVERY_EVERY == 0:
                t_r = time.perf_counter()
                T_r, s_r, f_r, _ = self._register(rgb, depth_m, window, haptics, seeded=True)
                t_register += time.perf_counter() - t_r
                _, div_r, hand_r = self._assess(T_r[None], f_r[None])
                # better: a higher score, or one the hand accepts where it contradicted the estimate
                better = s_r > score or judge.contradicted(*hand)
                if not judge.contradicted(*hand_r) and better and self._near_last_ok(T_r, t):
                    self.T, score, note, hand, diverged = T_r, s_r, "recovered", hand_r, div_r
                    feats = f_r[None]
                    status, suspect = judge.verdict(score, hand, diverged)
                    self._unconfirmed = not self._seen(f_r)
                else:
                    note = (note + "; " if note else "") + "recovery failed"
            self._lost_since_try = self._lost_since_try + 1 if suspect else 0
        else:
            self._lost_since_try = 0
        if status == "ok":
            self._last_ok, self._last_ok_t = self.T.copy(), t
        if self._unconfirmed and feats is not None and self._seen(feats):
            self._unconfirmed = False  # the recovered track now sees the tool
        status, unconfirmed = judge.reported(status, self._unconfirmed)  # the track goes on as scored
        for why in ([unconfirmed] if unconfirmed else []) + judge.notes(hand):
            note = (note + "; " if note else "") + why
        self._tips = tips
        self._features = feats  # of the reported pose (None: a diverged refinement): calibrate's samples
        attention = None
        if return_attention:
            attention = self._attention(rgb, depth_m, window)
        timings = {
            "validate": (t1 - t0) * 1e3,
            "refine": (t2 - t1 - t_score - (t_register if note == "registered" else 0.0)) * 1e3,
            **{f"{k}_per_iteration": float(np.mean(v)) for k, v in parts.items()},
            "total": (time.perf_counter() - t0) * 1e3,
        }
        if t_register:
            timings["register"] = t_register * 1e3
        timings["score"] = t_score * 1e3  # features and score of the refinement (no extra pass)
        return TrackResult(
            self.T.copy(),
            [np.asarray(p, dtype=np.float64) for p in poses],
            timings,
            status,
            attention,
            float(score),
            note,
        )

    def _fingertips(self, haptics: HapticRecord | None) -> np.ndarray | None:
        """This frame's fingertips in the camera frame (K,3) where the tracker knows T_cam_palm and the haptic
        record and uses them (the hand motion, the status's hand rules); else None."""
        uses = self.judge.uses_hand or self.hand_motion or self.contact_step
        if not uses or self.T_cam_palm is None or haptics is None:
            return None
        return self.handcheck.fingertips(haptics.joint_pos, self.T_cam_palm)

    def _hand_frame(self, haptics: HapticRecord | None, tips: np.ndarray | None):
        """This frame's `HandFrame` where the status uses the hand (a hand or contact bound, or a divergence
        model) and the fingertips `tips` are known; else None."""
        if not self.judge.uses_hand or tips is None:
            return None
        return self.handcheck.frame(haptics, self.T_cam_palm, tips)

    def _assess(self, P: np.ndarray, feats: np.ndarray | None):
        """The `kinefuse.track.status.Assessment` (score, P(diverged) or None, hand checks) of one pose P
        (1,4,4) whose last pass had the crop features `feats` (1,F; None: a diverged refinement, score 0),
        against this frame's hand (`HandCheck.check`)."""
        hand, g = self.handcheck.check(self._frame, P, self.T_cam_palm)
        return self.judge.assess(feats, hand, g)

    def _lean_on_touch(self, T_start: np.ndarray, T_refined: np.ndarray, feats, haptics, tips) -> np.ndarray:
        """With `contact_step`: the refinement's pose held back towards the update's start (the carried
        estimate) and then put on the touching fingertips (`tips`: this frame's, camera frame), both by how
        blind the crop is (`kinefuse.track.contact`); else, or without touching fingertips, the refinement's
        pose."""
        if not self.contact_step or tips is None:
            return T_refined
        from kinefuse.track.contact import blind_weight, contact_step, interpolate

        w = blind_weight(float(np.asarray(feats).reshape(-1)[FEATURES.index("vis")]))
        touching = self.handcheck.contact_tips(haptics, self.T_cam_palm, tips)
        if w <= 0 or touching is None:
            return T_refined
        T = interpolate(T_refined, T_start, w)
        T = contact_step(T, *touching, self.tool.surface, self.tool.length, weight=w)
        return self._carried(T)

    def _carried(self, T: np.ndarray) -> np.ndarray:
        """The estimate carried by the hand's motion, T, where it stays in the tracker's working range; else
        the last estimate (a fingertip fit that fails cannot move the estimate out of view)."""
        if np.all(np.isfinite(T)) and T[2, 3] >= MIN_TRACK_DEPTH_M:
            return T
        return self.T

    def _seen(self, f: np.ndarray) -> bool:
        """Whether a pose with the crop features f has the visual support that confirms a recovery without
        the hand (`RECOVERY_MIN_VIS`); always with a wrist camera's T_cam_palm (the recovery gate and the
        hand check it instead)."""
        if self.T_cam_palm is not None:
            return True
        return float(np.asarray(f).reshape(-1)[FEATURES.index("vis")]) >= RECOVERY_MIN_VIS

    def _near_last_ok(self, T: np.ndarray, t: float) -> bool:
        """Whether a recovered pose T is within the recovery gate of the last "ok" pose (always, without a
        wrist camera's T_cam_palm or an ok pose)."""
        if self.T_cam_palm is None or self._last_ok is None:
            return True
        if self._last_ok_t is None:
            self._last_ok_t = t
        reach = RECOVERY_GATE_CM + RECOVERY_GATE_CM_S * max(t - self._last_ok_t, 0.0)
        return float(np.linalg.norm(T[:3, 3] - self._last_ok[:3, 3])) * 100.0 <= reach

    def _priors(self, haptics: HapticRecord | None, seeded: bool) -> list:
        """Registration priors [(centre, axis)]: the fingertips (with T_cam_palm and a haptic record), and
        when `seeded` the last "ok" pose."""
        from kinefuse.track.handcheck import fingertip_prior

        priors = []
        if self.T_cam_palm is not None and haptics is not None:
            priors.append(fingertip_prior(self.hand, haptics.joint_pos, self.T_cam_palm))
        if seeded and self._last_ok is not None:
            priors.append((self._last_ok[:3, 3], self._last_ok[:3, :3] @ np.asarray(self.tool.axis)))
        return priors

    def _register(self, rgb, depth_m, window, haptics, seeded: bool) -> tuple:
        """(pose, score, its crop features, note) registered from this frame; without a prior: the current
        estimate, score 0."""
        from kinefuse.track.register import register

        priors = self._priors(haptics, seeded)
        if not priors:
            note = "recovery failed: no prior (T_cam_palm or an ok pose)"
            return self.T.copy(), 0.0, np.zeros(len(FEATURES)), note
        # only priors in the working range (a last ok pose or the fingertips may lie nearer the camera)
        priors = [p for p in priors if np.all(np.isfinite(p[0])) and p[0][2] >= MIN_TRACK_DEPTH_M]
        if not priors:
            note = f"recovery failed: no prior {MIN_TRACK_DEPTH_M * 100:g} cm or more in front of the camera"
            return self.T.copy(), 0.0, np.zeros(len(FEATURES)), note
        # the axis sign: the last ok pose's, else the grasp prior's (calibration.palm_axis), else none
        if seeded and self._last_ok is not None:
            hint = self._last_ok[:3, :3] @ np.asarray(self.tool.axis, np.float64)
        else:
            hint = self.handcheck.grasp_axis(self.T_cam_palm)
        window = window if self.model.uses_haptics else None
        T, score, f, _ = register(self, rgb, depth_m, window, priors, axis_hint=hint)
        return T, score, f, "registered"

    def _refine_batch(self, rgb, depth_m, window, H: np.ndarray, iterations: int) -> np.ndarray:
        """Refine N hypotheses (N,4,4) of one frame `iterations` passes: the last poses (N,4,4); the signal
        tap then holds the crops of the last pass."""
        poses = self.model.refine(
            rgb,
            depth_m,
            self.K,
            H,
            window,
            self.tool,
            iterations=iterations,
            autocast=self.bf16,
            zero_modalities=self.zero_modalities,
            touch=self._touch,
        )
        return np.asarray(poses[-1], dtype=np.float64)

    def _attention(self, rgb, depth_m, window) -> dict:
        import torch

        from kinefuse.models import make_crops

        A, B, _ = make_crops(
            rgb,
            depth_m,
            self.K,
            self.T,
            self.tool,
            self.model.cfg.crop_px,
            crop_ratio=self.model.cfg.crop_ratio,
        )
        h = torch.as_tensor(window)[None] if self.model.uses_haptics else None
        if h is not None and self.model.cfg.touch:
            h = self.model.with_touch(h, self.T[None], self._touch)
        with torch.no_grad():
            out = self.model(
                A,
                B,
                h,
                torch.as_tensor(self.T, dtype=torch.float32)[None],
                return_attention=True,
                zero_modalities=self.zero_modalities,
            )
        return {k: out["attn"][k][0].tolist() for k in ("trans", "rot")}
