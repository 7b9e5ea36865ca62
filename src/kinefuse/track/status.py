"""The one owner of an update's status: `StatusJudge` says "ok", "uncertain" or "lost", and whether the
update is suspect (worth re-registering), from its score, its checks against the hand and its P(diverged).

The inputs come from elsewhere: the score and P(diverged) from the checkpoint's `Calibration`
(`kinefuse.track.confidence`: the logistic models and the thresholds of its tracking.json), the hand checks
from `kinefuse.track.handcheck.HandCheck` (the estimate against the fingertips). The rules:

- The hand alone makes an estimate "lost" (`hand_lost`) where it left the hand (`off_hand`: its centre
  farther from the fingertips' centroid than `hand_max_cm`), a contacting fingertip is off its surface by
  more than the divergence tolerance (5 cm; `contact_off` past `contact_max_cm` below that makes it at most
  "uncertain": off, not lost), or it is turned end for end against the grasp (`flipped`: its long axis more
  than `flip_min_deg` from the grasp prior).
- Where the hand is known, a score of 0 (no depth agreement anywhere on the silhouette: no visual evidence
  for or against the estimate) is "uncertain", not "lost": the hand is then the only witness, and it says
  the tool is still held there.
- Otherwise a score >= `ok` is "ok"; below it, with a divergence model and the hand known, "lost" is a
  likely divergence (P(diverged) >= its threshold), else a score < `lost`; "uncertain" between.
- Suspect (`suspect`: the tracker's recovery re-registers it): the hand contradicts the estimate
  (`contradicted`), the score is below `lost` (including the score-0 updates called "uncertain": a
  registration is the only way to find a tool the estimate no longer covers), or the status is "lost".
- A recovery without the hand that has not yet seen the tool is reported at most "uncertain" (`reported`).

`kinefuse.track.Tracker` asks `assess` and `verdict` for every update; `kinefuse.tracktools.calibrate` fits
the divergence model's threshold against the same `hand_lost`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from kinefuse.track.confidence import DIVERGED_POS_CM, Calibration, hand_features
from kinefuse.track.handcheck import HandChecks


class Assessment(NamedTuple):
    """What the status is decided from: the score in [0, 1], P(diverged) (None: no divergence model or the
    hand not known) and the `HandChecks`."""

    score: float
    diverged: float | None
    hand: HandChecks


class Verdict(NamedTuple):
    """An update's status ("ok", "uncertain" or "lost") and whether it is suspect (worth re-registering)."""

    status: str
    suspect: bool


class StatusJudge:
    """The status rules (module docstring) with the thresholds and bounds of one `Calibration`."""

    def __init__(self, calibration: Calibration) -> None:
        self.calibration = calibration

    def assess(self, feats: np.ndarray | None, hand: HandChecks, g=None) -> Assessment:
        """The `Assessment` of one pose whose last pass had the crop features `feats` (1,F; None: a diverged
        refinement, score 0), checked against the hand (`hand`; `g`: its `HandCheck.geometry`, None where
        the hand is not known); P(diverged) where the calibration has a divergence model and the hand is
        known."""
        if feats is None:
            return Assessment(0.0, None, hand)
        cal = self.calibration
        score = float(cal.score(feats)[0])
        if g is None or cal.diverged is None:
            return Assessment(score, None, hand)
        return Assessment(score, float(cal.diverged.p(feats, hand_features(*g))[0]), hand)

    def verdict(self, score: float, hand: HandChecks, diverged: float | None) -> Verdict:
        """The `Verdict` of an update with this score, hand checks and P(diverged)."""
        hand_cm, contact_cm, flip_deg = hand
        return Verdict(
            self.status(score, hand_cm, contact_cm, diverged, flip_deg),
            self.suspect(score, hand_cm, contact_cm, diverged, flip_deg),
        )

    def reported(self, status: str, unconfirmed: bool) -> tuple[str, str]:
        """(status, note) as reported: a recovery without the hand that has not yet seen the tool
        (`unconfirmed`) is at most "uncertain" (the track goes on as scored)."""
        if unconfirmed and status == "ok":
            return "uncertain", "recovered on little of the tool: unconfirmed"
        return status, ""

    def notes(self, hand: HandChecks) -> list[str]:
        """What the hand says against an estimate, one note per rule it breaks."""
        hand_cm, contact_cm, flip_deg = hand
        out = []
        if self.flipped(flip_deg):
            out.append(f"turned {flip_deg:.0f} deg from the grasp")
        if self.off_hand(hand_cm):
            out.append(f"{hand_cm:.1f} cm from the fingertips")
        if self.contact_off(contact_cm):
            out.append(f"a touching fingertip {contact_cm:.1f} cm off the surface")
        return out

    def status(
        self,
        score: float,
        hand_cm: float | None = None,
        contact_cm: float | None = None,
        diverged: float | None = None,
        flip_deg: float | None = None,
    ) -> str:
        """ "ok", "uncertain" or "lost" for a score, the estimate's distance from the fingertips' centroid
        and its surface's gap to the contacting fingertips (cm; None = unknown: the score alone decides),
        its P(diverged) (`DivergedModel`; None = not known) and its long axis's angle from the grasp prior
        (deg; None = not known).
        "Lost" needs evidence of a divergence (> 5 cm or 45 deg): the estimate left the hand, or a
        contacting fingertip is off its surface by more than the divergence tolerance, or it is turned end
        for end against the grasp (`flipped`), or with P(diverged)
        the crops and the hand make a divergence likely, or without it the image partly disagrees with it
        (0 < score < lost). A contacting fingertip off the surface by less (`contact_max_cm` to 5 cm) makes
        it at most "uncertain": off, not lost (it is still re-registered: `suspect`).
        A score of 0 is no visual evidence either way (the tool hidden, the depth missing); where the hand
        is known, the hand still holds the tool where it is estimated, so that is "uncertain" (module
        docstring)."""
        cal = self.calibration
        if self.hand_lost(hand_cm, contact_cm, flip_deg):
            return "lost"
        hand_known = diverged is not None or (hand_cm is not None and cal.hand_max_cm is not None)
        if hand_known and score <= 0.0:
            return "uncertain"
        if score >= cal.ok:
            return "uncertain" if self.contact_off(contact_cm) else "ok"
        if diverged is not None and cal.diverged is not None:
            return "lost" if diverged >= cal.diverged.threshold else "uncertain"
        return "lost" if score < cal.lost else "uncertain"

    def suspect(
        self,
        score: float,
        hand_cm: float | None = None,
        contact_cm: float | None = None,
        diverged: float | None = None,
        flip_deg: float | None = None,
    ) -> bool:
        """Whether an update is worth re-registering (the tracker's recovery): its score is below `lost`, the
        hand contradicts it, or its status is "lost" (with P(diverged): a likely divergence whose score lies
        between `lost` and `ok`). Includes the score-0 updates that `status` calls "uncertain": a
        registration is the only way to find a tool that the estimate no longer covers."""
        if self.contradicted(hand_cm, contact_cm, flip_deg) or score < self.calibration.lost:
            return True
        return self.status(score, hand_cm, contact_cm, diverged, flip_deg) == "lost"

    @property
    def uses_hand(self) -> bool:
        """Whether the status reads the hand: a hand or contact bound, or a divergence model."""
        cal = self.calibration
        return cal.hand_max_cm is not None or cal.contact_max_cm is not None or cal.diverged is not None

    def contradicted(
        self, hand_cm: float | None, contact_cm: float | None = None, flip_deg: float | None = None
    ) -> bool:
        """Whether the hand contradicts an estimate: it left the hand (`off_hand`), a contacting fingertip
        is off its surface (`contact_off`), or it is turned end for end against the grasp (`flipped`)."""
        return self.off_hand(hand_cm) or self.contact_off(contact_cm) or self.flipped(flip_deg)

    def hand_lost(
        self, hand_cm: float | None, contact_cm: float | None = None, flip_deg: float | None = None
    ) -> bool:
        """Whether the hand alone makes an estimate "lost": it left the hand (`off_hand`), a contacting
        fingertip is off its surface by more than the divergence tolerance (`contact_off`), or it is turned
        end for end against the grasp (`flipped`)."""
        if self.off_hand(hand_cm) or self.flipped(flip_deg):
            return True
        return self.contact_off(contact_cm) and contact_cm > DIVERGED_POS_CM

    def flipped(self, flip_deg: float | None) -> bool:
        """Whether an estimate whose long axis lies this far (deg) from the grasp prior is turned end for end
        against the grasp (False where the rule does not apply: no angle, or no `flip_min_deg`)."""
        return (
            flip_deg is not None
            and self.calibration.flip_min_deg is not None
            and flip_deg > (self.calibration.flip_min_deg)
        )

    def contact_off(self, contact_cm: float | None) -> bool:
        """Whether an estimate whose surface is this far (cm) from the nearest contacting fingertip's sphere
        is contradicted by the contact sensors (False where the rule does not apply)."""
        bound = self.calibration.contact_max_cm
        return contact_cm is not None and bound is not None and contact_cm > bound

    def off_hand(self, hand_cm: float | None) -> bool:
        """Whether an estimate this far (cm) from the fingertips' centroid has left the hand (False where the
        rule does not apply: no distance, or no `hand_max_cm`)."""
        return (
            hand_cm is not None
            and self.calibration.hand_max_cm is not None
            and hand_cm > (self.calibration.hand_max_cm)
        )
