"""Per-update confidence of the tracker: a score in [0, 1] and a status "ok" / "uncertain" / "lost".

Signals (`crop_signals`), all from the crops of the last refinement iteration, so they cost no extra render
or network pass: the refiner's object focus predicts the tool's visible mask in the observed crop B; the
rendered silhouette of the hypothesis is where A's XYZ is non-zero. With a 2 px tolerance (the pencil is 2-3
px wide in a 64 px crop, so a plain IoU punishes a 1 px offset as much as a lost track):

- `prec`: share of the predicted visible mask that lies on the silhouette (robust to occlusion: an occluded
  tool has a smaller visible mask, still on the silhouette);
- `rec`: share of the silhouette covered by the predicted mask (drops under occlusion and when lost);
- `vis`: predicted visible pixels / silhouette pixels (clipped to 1);
- `depth_fit`: share of the agreed pixels (predicted and rendered) whose observed 3-D point lies within
  `DEPTH_TOL` mesh radii of the rendered one (0 for an all-zero depth frame);
- `sil_fit`: share of the silhouette pixels with such a depth agreement (no network involved);
- `col_fit`: 1 - the mean absolute RGB difference (0..1) between rendered and observed crop on the agreed
  pixels: what tells the pencil's tip from its end (a flipped pose has the same silhouette and depth).

The score is a logistic model of these features, `sigmoid(w . f + b)`, fitted on validation episodes by
`kinefuse.tracktools.calibrate` so that it estimates the probability that the estimate is within the "lost"
tolerance (position error <= 2 cm and long-axis angle <= 20 deg). The status thresholds come with it: score
>= `ok` is "ok", < `lost` is "lost", "uncertain" between. Both are stored beside the checkpoint's config.json
as `tracking.json` (`save_calibration`), with the tracker options they were fitted for (its "tracker" entry,
a `kinefuse.track.config.TrackerConfig`); a checkpoint without one falls back to `DEFAULT_CALIBRATION` with a
`CalibrationWarning`.

Haptic consistency (`hand_max_cm`): the tool is held, so an estimate whose centre lies farther from the
fingertips' centroid (camera frame, through the hand-eye transform) than the tool's centre ever was on the
calibration episodes, plus the lost tolerance, has left the hand: "lost" whatever its score (the tracker
checks it where it knows the hand: T_cam_palm and a haptic record). Where it knows the hand, a score of 0
(no depth agreement anywhere on the silhouette: no visual evidence for or against the estimate) is
"uncertain", not "lost": the hand is then the only witness, and it says the tool is still held there (the
tracker still re-registers such updates, `StatusJudge.suspect`). Otherwise the score's thresholds decide.

Contact consistency (`contact_max_cm`): a fingertip whose binary contact sensor fires touches the tool, so an
estimate whose surface lies farther than this from every contacting fingertip's sphere is contradicted by
the hand (`StatusJudge.contradicted`): re-registered, and "lost" where the gap passes the divergence
tolerance (5 cm), at most "uncertain" below it (an estimate a few centimetres off is not a lost one). The
tracker measures the gap to the tool's model points (`kinefuse.track.handcheck.contact_gap_cm`);
`kinefuse.tracktools.calibrate` sets the bound to the lost tolerance where the true poses of the calibration
episodes pass it on >= 99 % of their contact frames (a hand whose contact sensors also fire on other things
leaves it off: None).

Divergence (`diverged`, a `DivergedModel`): where the tracker knows the hand, a logistic model of the crop
features and four hand features together (`hand_features`: the distance from the fingertips' centroid, the
gap to the contacting fingertips, whether one touches, the angle between the tool's long axis and the
fingertips' principal direction) estimates P(diverged): off by more than 5 cm or 45 deg, issue 14's loss of
track. There "lost" is that likely divergence or the hand's contradiction; a low score without either is
"uncertain" (an estimate a few centimetres off, which the tracker still re-registers: `suspect` keeps the
score's rule and adds every "lost").

This module holds the numbers (the score's and the divergence model's weights, the thresholds and bounds of
tracking.json); the rules that turn them into a status are `kinefuse.track.status.StatusJudge`'s, the
estimate's checks against the hand `kinefuse.track.handcheck.HandCheck`'s.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

if TYPE_CHECKING:
    from kinefuse.track.config import TrackerConfig

CALIBRATION_FILE = "tracking.json"
FEATURES = ("prec", "rec", "vis", "depth_fit", "sil_fit", "col_fit")
TOL_PX = 2  # silhouette / mask agreement tolerance (crop pixels)
DEPTH_TOL = 0.1  # observed vs rendered point distance counted as agreement (mesh radii; pencil: 7.5 mm)
MIN_PX = 4  # fewer predicted or rendered pixels than this: no evidence (features 0)
STATUSES = ("ok", "uncertain", "lost")

# "lost" as the calibration labels it: the estimate is off by more than this
LOST_POS_CM = 2.0
LOST_AXIS_DEG = 20.0
# diverged (issue 14's loss of track: what "lost" reports where the hand is known): off by more than this
DIVERGED_POS_CM = 5.0
DIVERGED_AXIS_DEG = 45.0

# Where the tracker knows the hand: the estimate against the fingertips (`hand_features`)
HAND_FEATURES = ("hand_dist", "contact_gap", "touching", "tip_axis")


def within_tolerance(pos_cm, axis_deg) -> np.ndarray:
    """Bool array: the estimates within the task tolerance, position <= LOST_POS_CM and long-axis angle <=
    LOST_AXIS_DEG (what "ok" promises; NaN errors, no ground truth: never)."""
    return (np.asarray(pos_cm) <= LOST_POS_CM) & (np.asarray(axis_deg) <= LOST_AXIS_DEG)


def hand_features(hand_cm, contact_cm, tip_axis_deg) -> np.ndarray:
    """The hand features (N, len(HAND_FEATURES)) of N estimates, scaled to about 0..1: the centre's distance
    from the fingertips' centroid (/ 5 cm), the surface's gap to the contacting fingertips (clipped to
    -1..5 cm, / 2 cm; 0 without contact), whether a fingertip reports contact, and the angle between the
    tool's long axis and the fingertips' principal direction (/ 45 deg)."""
    hand = np.atleast_1d(np.asarray(hand_cm, np.float64))
    gap = np.broadcast_to(np.asarray(np.nan if contact_cm is None else contact_cm, np.float64), hand.shape)
    touching = np.isfinite(gap)
    return np.stack(
        (
            hand / 5.0,
            np.where(touching, np.clip(np.nan_to_num(gap), -1.0, 5.0), 0.0) / 2.0,
            touching.astype(np.float64),
            np.broadcast_to(np.asarray(tip_axis_deg, np.float64), hand.shape) / 45.0,
        ),
        axis=-1,
    )


def _sigmoid(z: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.clip(z, -50.0, 50.0)))


def _check_weights(name: str, weights, bias, n: int) -> None:
    from kinefuse.errors import InputError

    if len(weights) != n or not np.all(np.isfinite([*weights, bias])):
        raise InputError(f"calibration {name}: expected {n} finite weights and a bias")


@dataclass
class DivergedModel:
    """P(diverged) of an update where the tracker knows the hand (T_cam_palm and a haptic record): a logistic
    model of the crop features and the hand features together (`FEATURES` + `HAND_FEATURES`); diverged = off
    by more than 5 cm or 45 deg (long axis), issue 14's loss of track.

    Attributes:
        weights, bias: the logistic model.
        threshold: P(diverged) >= this is status "lost" (where the score has visual evidence).
    """

    weights: list[float]
    bias: float
    threshold: float

    def __post_init__(self) -> None:
        from kinefuse.errors import InputError

        _check_weights("diverged weights", self.weights, self.bias, len(FEATURES) + len(HAND_FEATURES))
        if not (0.0 <= self.threshold <= 1.0):
            raise InputError(f"calibration diverged threshold: need 0 <= threshold ({self.threshold}) <= 1")

    def p(self, feats: np.ndarray, hand: np.ndarray) -> np.ndarray:
        """P(diverged) of N estimates from their crop features (N,6) and hand features (N,4)."""
        x = np.concatenate((np.asarray(feats, np.float64), hand), -1)
        return _sigmoid(x @ np.asarray(self.weights) + self.bias)


class CalibrationWarning(UserWarning):
    """A checkpoint has no tracking.json: the tracker's score uses the documented default calibration."""


@dataclass
class Calibration:
    """Score model and status thresholds of one checkpoint.

    Attributes:
        weights: logistic weights, one per name in `features`; bias: its intercept.
        ok: score >= ok is "ok"; lost: score < lost is "lost"; between is "uncertain".
        features: the feature names the weights belong to (`FEATURES`).
        info: how it was calibrated (data, episodes, AUROC, ...); not used by the tracker.
        palm_axis: the grasp prior, the tool's long axis in the palm frame (unit 3-vector, the mean over the
            calibration episodes, kept only where >= 95 % of their frames agree with it in sign): fixes the
            axis sign of a first registration; None = no prior (registration compares colours instead).
        hand_max_cm: an estimate whose centre is farther than this (cm) from the fingertips' centroid is
            "lost" whatever its score (see the module docstring); None = off.
        contact_max_cm: an estimate whose surface is farther than this (cm) from every fingertip that
            reports contact is "lost" whatever its score (module docstring); None = off.
        flip_min_deg: an estimate whose long axis lies more than this (deg) from the grasp prior
            (`palm_axis` through T_cam_palm) is turned end for end against the grasp: "lost" whatever its
            score, re-registered, and refused as a recovered pose (the hand holds the tool one way round);
            None = off.
        iterations: the refinement passes per update of the tracks it was fitted on (the features of a
            one-pass update are not those of a two-pass one); the Tracker's default; None = not fitted
            (the default calibration: the Tracker then uses the paper's 2).
        diverged: where the tracker knows the hand, status "lost" is a likely divergence by this model
            (`DivergedModel`: crop and hand features together) instead of score < lost; None = the score's
            thresholds everywhere.
        tracker: the tracker options it was fitted for (a `kinefuse.track.config.TrackerConfig`, saved as
            tracking.json's "tracker" by `kinefuse calibrate`): a Tracker given no config runs with them;
            None = not stored (files written before the entry: the Tracker's defaults).
        source: where it was read from ("default" for DEFAULT_CALIBRATION); not saved.
    """

    weights: list[float]
    bias: float
    ok: float = 0.6
    lost: float = 0.3
    features: list[str] = field(default_factory=lambda: list(FEATURES))
    info: dict = field(default_factory=dict)
    palm_axis: list[float] | None = None
    hand_max_cm: float | None = None
    contact_max_cm: float | None = None
    flip_min_deg: float | None = None
    iterations: int | None = None
    diverged: DivergedModel | None = None
    tracker: TrackerConfig | None = None
    source: str = "default"

    def __post_init__(self) -> None:
        from kinefuse.errors import InputError

        if list(self.features) != list(FEATURES):
            raise InputError(f"calibration features {self.features}: expected {list(FEATURES)}")
        _check_weights("weights", self.weights, self.bias, len(FEATURES))
        if isinstance(self.diverged, dict):
            try:
                self.diverged = DivergedModel(**self.diverged)
            except TypeError as e:
                raise InputError(f"calibration diverged: {e}") from e
        if self.tracker is not None:
            from kinefuse.track.config import TrackerConfig

            if not isinstance(self.tracker, TrackerConfig):
                try:
                    self.tracker = TrackerConfig.from_dict(self.tracker)
                except InputError as e:
                    raise InputError(f"calibration tracker: {e}") from e
        if not (0.0 <= self.lost <= self.ok <= 1.0):
            raise InputError(f"calibration thresholds: need 0 <= lost ({self.lost}) <= ok ({self.ok}) <= 1")
        if self.palm_axis is not None:
            a = np.asarray(self.palm_axis, np.float64)
            if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-6:
                raise InputError(f"calibration palm_axis: expected a non-zero 3-vector, got {self.palm_axis}")
            self.palm_axis = (a / np.linalg.norm(a)).tolist()
        if self.hand_max_cm is not None and not (np.isfinite(self.hand_max_cm) and self.hand_max_cm > 0):
            raise InputError(
                f"calibration hand_max_cm: expected a positive number or null, got {self.hand_max_cm}"
            )
        if self.contact_max_cm is not None and not (
            np.isfinite(self.contact_max_cm) and self.contact_max_cm > 0
        ):
            raise InputError(
                f"calibration contact_max_cm: expected a positive number or null, got {self.contact_max_cm}"
            )
        if self.flip_min_deg is not None and not (
            np.isfinite(self.flip_min_deg) and 90.0 <= self.flip_min_deg <= 180.0
        ):
            raise InputError(
                f"calibration flip_min_deg: expected 90-180 deg or null, got {self.flip_min_deg}"
            )
        if self.flip_min_deg is not None and self.palm_axis is None:
            raise InputError("calibration flip_min_deg: needs the grasp prior palm_axis")
        if self.iterations is not None and (
            isinstance(self.iterations, bool) or not isinstance(self.iterations, int) or self.iterations < 1
        ):
            raise InputError(
                f"calibration iterations: expected an integer >= 1 or null, not {self.iterations}"
            )

    def score(self, feats: np.ndarray) -> np.ndarray:
        """Scores in [0, 1] of N,len(FEATURES) features (or one vector). No depth agreement anywhere on the
        silhouette (an all-zero depth frame, a window off the image, a fully hidden tool) is no evidence that
        the tool is there: score 0, whatever the weights."""
        f = np.asarray(feats, dtype=np.float64)
        s = _sigmoid(f @ np.asarray(self.weights) + self.bias)
        return np.where(f[..., FEATURES.index("sil_fit")] > 0, s, 0.0)

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("source")
        if self.tracker is None:
            d.pop("tracker")  # no entry, as the files written before it
        else:
            d["tracker"] = self.tracker.to_dict()
        return {"format": "kinefuse-tracking-calibration", "version": 1, **d}


# Hand-set before any calibration (documented in docs/tracking.md): agreement of the predicted mask with the
# silhouette and of the depth on it; a frame with none of both scores ~0.02, a clean match ~0.9.
DEFAULT_CALIBRATION = Calibration(weights=[2.0, 1.0, 0.0, 4.0, 2.0, 0.0], bias=-5.0, ok=0.6, lost=0.3)


def save_calibration(run_dir: str | Path, cal: Calibration) -> Path:
    """Write `cal` as run_dir/tracking.json (atomically)."""
    from kinefuse.fileio import atomic_write_json

    path = Path(run_dir) / CALIBRATION_FILE
    atomic_write_json(path, cal.to_dict())
    return path


def load_calibration(run_dir: str | Path | None) -> Calibration:
    """The calibration stored with a checkpoint; `DEFAULT_CALIBRATION` with a `CalibrationWarning` when the
    run folder has no tracking.json (or run_dir is None). A tracking.json that cannot be read is an
    InputError naming it."""
    from kinefuse.errors import InputError

    path = None if run_dir is None else Path(run_dir) / CALIBRATION_FILE
    if path is None or not path.is_file():
        where = "the model came without a run folder" if path is None else f"{path} does not exist"
        warnings.warn(
            f"tracking confidence: {where}; using the default (uncalibrated) score thresholds "
            f"ok >= {DEFAULT_CALIBRATION.ok}, lost < {DEFAULT_CALIBRATION.lost} (docs/tracking.md; "
            "calibrate with kinefuse calibrate)",
            CalibrationWarning,
            stacklevel=3,
        )
        return Calibration(**{**asdict(DEFAULT_CALIBRATION), "source": "default"})
    try:
        d = json.loads(path.read_text())
        if d.get("format") != "kinefuse-tracking-calibration":
            raise ValueError("not a kinefuse tracking calibration")
        keys = ("weights", "bias", "ok", "lost", "features", "info", "palm_axis", "hand_max_cm")
        keys += ("contact_max_cm", "flip_min_deg", "iterations", "diverged", "tracker")
        kw = {k: d[k] for k in keys if k in d}
        kw.setdefault("iterations", kw.get("info", {}).get("iterations"))  # files written before the field
        return Calibration(**kw, source=str(path))
    except (OSError, ValueError, TypeError, KeyError) as e:
        raise InputError(f"{path}: unreadable tracking calibration ({e})") from e


def _dilate(m: torch.Tensor, px: int) -> torch.Tensor:
    """Boolean masks (N,C,S,S) dilated by `px` pixels (a (2px+1)^2 square), channel by channel."""
    return torch.nn.functional.max_pool2d(m.float(), 2 * px + 1, 1, px) > 0


def crop_signals(A: torch.Tensor, B: torch.Tensor, mask_logits: torch.Tensor | None) -> np.ndarray:
    """Features (N, len(FEATURES)) of N hypotheses from their crops A, B (N,6,S,S) and the predicted visible
    mask logits (N,1,S,S; None for a model without an object focus: the mask is then the silhouette pixels
    whose depth agrees, so prec = depth_fit and only the depth signals carry information)."""
    A, B = A.float(), B.float()
    sil = A[:, 3:].abs().sum(1) > 0
    valid = B[:, 3:].abs().sum(1) > 0
    close = ((A[:, 3:] - B[:, 3:]).norm(dim=1) < DEPTH_TOL) & valid & sil
    if mask_logits is None:
        pred = close
    else:
        pred = mask_logits.float()[:, 0] > 0.0
    agreed = pred & sil
    # every pixel count in one reduction (exact integers): the update's scoring is mostly per-op overhead
    sil_d, pred_d = _dilate(torch.stack((sil, pred), 1), TOL_PX).unbind(1)
    counts = torch.stack((sil, pred, pred & sil_d, sil & pred_d, agreed, close & agreed, close), 1)
    n_sil, n_pred, n_prec, n_rec, n_agreed, n_close_agreed, n_close = counts.sum((2, 3)).float().unbind(1)
    prec = n_prec / n_pred.clamp(min=1)
    rec = n_rec / n_sil.clamp(min=1)
    vis = (n_pred / n_sil.clamp(min=1)).clamp(max=1.0)
    depth_fit = n_close_agreed / n_agreed.clamp(min=1)
    sil_fit = n_close / n_sil.clamp(min=1)
    diff = (A[:, :3] - B[:, :3]).abs().mean(1)
    col_fit = 1.0 - (diff * agreed).sum((1, 2)) / n_agreed.clamp(min=1)
    col_fit = torch.where(n_agreed > 0, col_fit, torch.zeros_like(col_fit))
    f = torch.stack((prec, rec, vis, depth_fit, sil_fit, col_fit), dim=1)
    none = (n_pred < MIN_PX) | (n_sil < MIN_PX)
    f[none] = 0.0
    return f.cpu().numpy().astype(np.float64)


class SignalTap:
    """Keeps the crops and mask logits of the last pass through a refiner's visual encoder (a forward hook),
    so the tracker scores a refinement without another render or network pass."""

    def __init__(self, model) -> None:
        self.A = self.B = self.mask_logits = None
        self._handle = model.visual.register_forward_hook(self._hook)

    def _hook(self, module, inputs, output) -> None:
        self.A, self.B = inputs[0].detach(), inputs[1].detach()
        logits = output[1] if isinstance(output, tuple) else None
        self.mask_logits = None if logits is None else logits.detach()

    def features(self) -> np.ndarray:
        """Features of the last pass (N, len(FEATURES))."""
        if self.A is None:
            raise RuntimeError("SignalTap: no pass recorded yet")
        return crop_signals(self.A, self.B, self.mask_logits)

    def clear(self) -> None:
        self.A = self.B = self.mask_logits = None


def fit_logistic(X: np.ndarray, y: np.ndarray, l2: float = 1e-2, iters: int = 50) -> tuple[np.ndarray, float]:
    """L2-regularised logistic regression by Newton's method: (weights, bias), P(y=1|x) = sigmoid(x.w+b)."""
    X = np.asarray(X, np.float64)
    y = np.asarray(y, np.float64)
    Xb = np.c_[X, np.ones(len(X))]
    w = np.zeros(Xb.shape[1])
    reg = l2 * np.eye(Xb.shape[1])
    reg[-1, -1] = 0.0
    for _ in range(iters):
        p = 1.0 / (1.0 + np.exp(-np.clip(Xb @ w, -50, 50)))
        g = Xb.T @ (p - y) + reg @ w
        H = (Xb * (p * (1 - p))[:, None]).T @ Xb + reg + 1e-9 * np.eye(len(w))
        step = np.linalg.solve(H, g)
        w -= step
        if np.abs(step).max() < 1e-8:
            break
    return w[:-1], float(w[-1])


def auroc(score_pos: np.ndarray, score_neg: np.ndarray) -> float:
    """Probability that a positive scores above a negative (ties count half): the area under the ROC curve."""
    a, b = np.asarray(score_pos, np.float64), np.asarray(score_neg, np.float64)
    if len(a) == 0 or len(b) == 0:
        return float("nan")
    allv = np.r_[a, b]
    order = allv.argsort(kind="mergesort")
    ranks = np.empty(len(allv))
    ranks[order] = np.arange(1, len(allv) + 1)
    for v in np.unique(allv):  # average ranks of ties
        idx = allv == v
        ranks[idx] = ranks[idx].mean()
    return float((ranks[: len(a)].sum() - len(a) * (len(a) + 1) / 2) / (len(a) * len(b)))
