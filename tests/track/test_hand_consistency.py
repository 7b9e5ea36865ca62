"""Haptic consistency of the tracker's status (issue 14): an estimate that left the hand is "lost" whatever
its score; in the hand, the score decides as before."""

import dataclasses
import warnings

import numpy as np
import pytest

from kinefuse.errors import InputError
from kinefuse.track.confidence import (
    DEFAULT_CALIBRATION,
    FEATURES,
    HAND_FEATURES,
    Calibration,
    CalibrationWarning,
    DivergedModel,
    hand_features,
    load_calibration,
    save_calibration,
)
from kinefuse.track.config import TrackerConfig
from kinefuse.track.handcheck import hand_distance_cm
from kinefuse.track.status import StatusJudge
from kinefuse.track.tracker import Tracker
from kinefuse.tracktools.offline import record_of

DEFAULT = DEFAULT_CALIBRATION


@pytest.fixture(scope="module")
def sim():
    """Three clean 640x480 simulated frames, their T_cam_palm, the shipped V-only checkpoint and its
    calibration with a hand bound."""
    from kinefuse.sim.config import EpisodeConfig
    from kinefuse.sim.episode import simulate_episode
    from kinefuse.track.pretrained import pretrained
    from kinefuse.tracktools.demo import frames_of

    arrays, _ = simulate_episode(EpisodeConfig(frames=3), seed=5)
    run = pretrained("vonly-cpu")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CalibrationWarning)
        cal = load_calibration(run)
    return frames_of(arrays), arrays["T_cam_palm"], run, dataclasses.replace(cal, hand_max_cm=6.0)


def test_status_with_the_hand_bound():
    cal = dataclasses.replace(DEFAULT_CALIBRATION, hand_max_cm=5.0)
    j = StatusJudge(cal)
    assert j.status(0.95, 7.0) == "lost"  # left the hand: lost whatever the score
    assert j.status(0.95, 2.0) == "ok" and j.status(0.2, 2.0) == "lost"  # in the hand: the score decides
    # ... except a score of 0, no visual evidence either way: the hand still holds it there
    assert j.status(0.0, 2.0) == "uncertain" and j.status(0.0, 7.0) == "lost"
    # recovery still re-registers every low score, and what left the hand
    assert j.suspect(0.0, 2.0) and j.suspect(0.2, 2.0) and j.suspect(0.95, 7.0)
    assert not j.suspect(0.95, 2.0) and not j.suspect(0.45, 2.0) and j.suspect(0.0, None)
    assert j.status(0.45, None) == "uncertain" and j.status(0.0, None) == "lost"  # no hand known: the score
    assert StatusJudge(DEFAULT).status(0.95, 7.0) == "ok"  # no bound calibrated: the hand is not consulted


def test_hand_bound_round_trip_and_validation(tmp_path):
    cal = dataclasses.replace(DEFAULT_CALIBRATION, hand_max_cm=5.7)
    save_calibration(tmp_path, cal)
    assert load_calibration(tmp_path).hand_max_cm == 5.7
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InputError, match="hand_max_cm"):
            Calibration(weights=[0.0] * 6, bias=0.0, hand_max_cm=bad)


def _moved_off_along_the_palm_normal(sim, metres, record, cal=None) -> dict:
    """{recovery: the TrackResult of frame 1}: tracked from the truth on frame 0, then the estimate moved
    `metres` along the palm normal before frame 1's update (with `record`), without and with recovery."""
    frames, T_cam_palm, run, sim_cal = sim
    cal = sim_cal if cal is None else cal
    fr = frames[1]
    out = {}
    for recovery in (False, True):
        trk = Tracker.from_run(
            run, K=fr["K"], T_cam_palm=T_cam_palm, calibration=cal, config=TrackerConfig(recovery=recovery)
        )
        trk.reset(frames[0]["T_cam_obj"])
        trk.update(frames[0]["rgb"], frames[0]["depth"], record_of(frames[0]), 0.0)
        T = fr["T_cam_obj"].copy()
        T[:3, 3] += trk.T_cam_palm[:3, :3] @ np.array([0.0, 0.0, metres])
        trk.T = T
        out[recovery] = trk.update(fr["rgb"], fr["depth"], record, 1 / 30)
    return out


@pytest.mark.slow
def test_an_estimate_that_left_the_hand_is_lost_and_recovered(sim):
    frames, T_cam_palm, run, cal = sim
    fr = frames[1]
    hand = Tracker.from_run(run, K=fr["K"], calibration=cal).hand
    assert hand_distance_cm(hand, record_of(fr).joint_pos, T_cam_palm, fr["T_cam_obj"]) < cal.hand_max_cm
    out = _moved_off_along_the_palm_normal(sim, 0.12, record_of(fr))  # 12 cm away
    assert out[False].status == "lost" and "cm from the fingertips" in out[False].note
    assert out[True].note == "recovered" and out[True].status != "lost"
    err = np.linalg.norm(out[True].T_cam_obj[:3, 3] - fr["T_cam_obj"][:3, 3])
    assert err < 0.02, err


@pytest.mark.slow
def test_a_recovery_may_not_jump_farther_than_the_tool_can_move(sim, monkeypatch):
    """The recovery gate: a registered pose farther from the last ok pose than the lost tolerance plus the
    tool's in-hand motion since is refused, however well it scores; given time, the same pose is taken."""
    from kinefuse.track import tracker as tracker_module

    frames, T_cam_palm, run, cal = sim
    fr = frames[1]
    got = {}
    for later_s in (1 / 30, 1.0):
        trk = Tracker.from_run(run, K=fr["K"], T_cam_palm=T_cam_palm, calibration=cal)
        trk.reset(frames[0]["T_cam_obj"])
        trk.update(frames[0]["rgb"], frames[0]["depth"], record_of(frames[0]), 0.0)
        far = fr["T_cam_obj"].copy()
        far[:3, 3] += np.array([0.04, 0.0, 0.0])  # 4 cm from the last ok pose, still in the hand
        registered = (far.copy(), 0.99, np.ones(len(FEATURES)), "registered")
        monkeypatch.setattr(trk, "_register", lambda *a, r=registered, **k: r)
        off = fr["T_cam_obj"].copy()
        off[:3, 3] += trk.T_cam_palm[:3, :3] @ np.array([0.0, 0.0, 0.12])  # left the hand: suspect
        trk.T = off
        got[later_s] = trk.update(fr["rgb"], fr["depth"], record_of(fr), later_s)
    reach = tracker_module.RECOVERY_GATE_CM + tracker_module.RECOVERY_GATE_CM_S / 30
    assert reach < 4.0 < tracker_module.RECOVERY_GATE_CM + tracker_module.RECOVERY_GATE_CM_S * 1.0
    assert "recovery failed" in got[1 / 30].note  # 4 cm in one frame: refused
    assert got[1.0].note == "recovered"  # 4 cm in a second: within reach


@pytest.mark.slow
def test_an_update_reported_lost_is_re_registered(sim, monkeypatch):
    """Recovery re-registers an update whose status is "lost" (issue 14, item 3) whatever its score (a likely
    divergence by the divergence model is suspect too); open loop never."""
    frames, T_cam_palm, run, cal = sim
    status, lost = StatusJudge.status, []
    monkeypatch.setattr(StatusJudge, "status", lambda self, *a: "lost" if lost else status(self, *a))
    fr = frames[1]
    notes = {}
    for recovery in (True, False):
        trk = Tracker.from_run(
            run, K=fr["K"], T_cam_palm=T_cam_palm, calibration=cal, config=TrackerConfig(recovery=recovery)
        )
        trk.reset(frames[0]["T_cam_obj"])
        lost.clear()
        trk.update(frames[0]["rgb"], frames[0]["depth"], record_of(frames[0]), 0.0)
        lost.append(1)  # from here every update is "lost"
        calls = []
        registered = (fr["T_cam_obj"].copy(), 1.0, np.ones(len(FEATURES)), "registered")
        monkeypatch.setattr(trk, "_register", lambda *a, r=registered, c=calls, **k: c.append(1) or r)
        notes[recovery] = (trk.update(fr["rgb"], fr["depth"], record_of(fr), 1 / 30).note, len(calls))
    assert notes[True] == ("recovered", 1)
    assert notes[False][1] == 0 and "recover" not in notes[False][0]


def test_status_with_the_contact_bound():
    """A fingertip that reports contact off the estimate's surface contradicts it: worth re-registering, and
    "lost" whatever the score beyond the divergence tolerance (5 cm), at most "uncertain" within it; within
    the bound, or without one, the other rules decide."""
    cal = dataclasses.replace(DEFAULT_CALIBRATION, contact_max_cm=2.0)
    j = StatusJudge(cal)
    assert j.status(0.95, None, 6.0) == "lost" and j.suspect(0.95, None, 6.0)
    assert j.status(0.95, None, 3.0) == "uncertain" and j.suspect(0.95, None, 3.0)  # off, not lost
    assert j.status(0.2, None, 3.0) == "lost"  # ... unless the score says so
    assert j.contradicted(None, 3.0) and not j.contradicted(None, 1.0) and not j.contradicted(None)
    assert j.hand_lost(None, 6.0) and not j.hand_lost(None, 3.0)
    assert j.status(0.95, None, 1.0) == "ok" and not j.suspect(0.95, None, 1.0)
    assert j.status(0.0, 2.0, 6.0) == "lost"  # no visual evidence, but the touch contradicts it
    held = dataclasses.replace(cal, hand_max_cm=5.7)  # the hand known: a score of 0 is no evidence either way
    jh = StatusJudge(held)
    assert jh.status(0.0, 2.0, 3.0) == "uncertain" and jh.suspect(0.0, 2.0, 3.0)
    assert StatusJudge(DEFAULT).status(0.95, None, 9.0) == "ok"  # no bound calibrated: contacts not consulted


def test_contact_bound_round_trip_and_validation(tmp_path):
    save_calibration(tmp_path, dataclasses.replace(DEFAULT_CALIBRATION, contact_max_cm=2.0))
    assert load_calibration(tmp_path).contact_max_cm == 2.0
    for bad in (0.0, -1.0, float("inf")):
        with pytest.raises(InputError, match="contact_max_cm"):
            Calibration(weights=[0.0] * 6, bias=0.0, contact_max_cm=bad)


def test_contact_gap_of_a_fingertip_on_and_off_the_pencil():
    from scipy.spatial import cKDTree

    from kinefuse.objects import get_tool
    from kinefuse.track.handcheck import contact_gap_cm

    tool = get_tool("pencil")
    surface = cKDTree(tool.model_points)
    T = np.eye(4)
    T[:3, 3] = (0.0, 0.0, 0.4)  # the pencil 40 cm in front of the camera, along the optical axis
    half = tool.model_points[:, 0].max()  # the pencil's half width along x
    touching = np.array([[half + 0.012, 0.0, 0.4]]), np.array([0.012])  # a 12 mm fingertip sphere on it
    assert abs(contact_gap_cm(surface, touching, T)) < 0.3
    away = touching[0] + np.array([0.03, 0.0, 0.0]), touching[1]
    assert contact_gap_cm(surface, away, T) == pytest.approx(3.0, abs=0.3)


@pytest.mark.slow
def test_an_estimate_off_the_touching_fingertips_is_lost_and_recovered(sim):
    """The pose 8 cm off along the palm normal with the centroid rule off: the touching fingertips flag it
    (the note names them), and recovery brings it back."""
    from kinefuse.track.handcheck import contact_gap_cm, contact_tips

    frames, T_cam_palm, run, cal = sim
    fr = frames[1]
    cal = dataclasses.replace(cal, hand_max_cm=None, contact_max_cm=2.0)
    rec = record_of(fr)
    trk = Tracker.from_run(run, K=fr["K"], T_cam_palm=T_cam_palm, calibration=cal)
    hand = trk.hand
    # touch where the fingertips really are on the tool: the contact joints of fingers within 1 cm of it
    from scipy.spatial import cKDTree

    surface = cKDTree(trk.tool.model_points)
    contact = np.zeros(hand.n_joints)
    for f in hand.fingers:
        j = [hand.joint_names.index(n) for n in f.joints if hand.contact_mask[hand.joint_names.index(n)]][-1]
        one = np.zeros(hand.n_joints)
        one[j] = 1.0
        tips = contact_tips(hand, rec.joint_pos, one, T_cam_palm)
        if contact_gap_cm(surface, tips, fr["T_cam_obj"]) < 1.0:
            contact[j] = 1.0
    assert contact.any(), "no fingertip near the tool in this frame"
    rec = dataclasses.replace(rec, contact=contact)
    out = _moved_off_along_the_palm_normal(sim, 0.08, rec, cal)
    assert out[False].status == "lost" and "touching fingertip" in out[False].note, out[False].note
    assert out[True].note == "recovered" and out[True].status != "lost"
    assert np.linalg.norm(out[True].T_cam_obj[:3, 3] - fr["T_cam_obj"][:3, 3]) < 0.02


def test_calibration_turns_the_contact_rule_on_only_where_true_poses_pass_it(tiny_data):
    from kinefuse.data.dataset import FrameDataset
    from kinefuse.hand import load_hand
    from kinefuse.objects import get_tool
    from kinefuse.tracktools.calibrate import contact_bound

    eps = FrameDataset(tiny_data, split="val").episodes
    tool = get_tool("pencil")
    bound, info = contact_bound(eps, load_hand(), tool)
    assert info["contact_frames"] > 0 and info["contact_true_within_share"] >= 0.99 and bound == 2.0
    moved = dataclasses.replace(tool, model_points=tool.model_points + np.array([0.06, 0.0, 0.0]))
    bound, info = contact_bound(eps, load_hand(), moved)  # a mesh that is not where the fingers touch
    assert bound is None and info["contact_true_within_share"] < 0.99


def _diverged(**kw) -> DivergedModel:
    """A divergence model whose P(diverged) rises with the distance from the fingertips."""
    w = [0.0] * (len(FEATURES) + len(HAND_FEATURES))
    w[len(FEATURES)] = 4.0  # hand_dist (/ 5 cm)
    return DivergedModel(**{"weights": w, "bias": -4.0, "threshold": 0.5, **kw})


def test_hand_features_are_scaled_and_say_whether_a_fingertip_touches():
    h = hand_features([5.0, 2.5], None, [45.0, 0.0])
    assert np.allclose(h, [[1.0, 0.0, 0.0, 1.0], [0.5, 0.0, 0.0, 0.0]])
    h = hand_features([1.0, 1.0], np.array([4.0, 99.0]), [0.0, 0.0])
    assert np.allclose(h[:, 1:3], [[2.0, 1.0], [2.5, 1.0]])  # the gap is clipped to 5 cm


def test_status_with_the_divergence_model():
    """With P(diverged) (the hand known): "ok" by the score, "lost" only for a likely divergence (a low
    score alone is "uncertain", still re-registered); the hand rules and the no-evidence rule as before."""
    cal = dataclasses.replace(DEFAULT_CALIBRATION, diverged=_diverged(), hand_max_cm=5.7)
    j = StatusJudge(cal)
    assert j.status(0.9, 2.0, None, 0.9) == "ok"
    assert j.status(0.2, 2.0, None, 0.3) == "uncertain" and j.suspect(0.2, 2.0)
    assert j.status(0.45, 2.0, None, 0.6) == "lost" and not j.suspect(0.45, 2.0)
    assert j.suspect(0.45, 2.0, None, 0.6) and not j.suspect(0.45, 2.0, None, 0.3)  # recovery on "lost"
    assert j.status(0.2, 2.0) == "lost"  # no P(diverged): the score's thresholds
    assert j.status(0.0, 2.0, None, 0.9) == "uncertain"  # no visual evidence: the hand holds it there
    assert j.status(0.9, 7.0, None, 0.1) == "lost"  # left the hand: lost whatever the score


def test_divergence_model_round_trip_and_validation(tmp_path):
    save_calibration(tmp_path, dataclasses.replace(DEFAULT_CALIBRATION, diverged=_diverged()))
    back = load_calibration(tmp_path).diverged
    assert back == _diverged()
    f, near, far = np.ones((1, len(FEATURES))), hand_features(1.0, None, 0.0), hand_features(8.0, None, 0.0)
    assert back.p(f, near) < 0.5 < back.p(f, far)
    with pytest.raises(InputError, match="diverged weights"):
        _diverged(weights=[0.0] * len(FEATURES))
    with pytest.raises(InputError, match="diverged threshold"):
        _diverged(threshold=1.5)
    with pytest.raises(InputError, match="calibration diverged"):
        Calibration(weights=[0.0] * 6, bias=0.0, diverged={"weights": [0.0]})


def _tracking_like_samples(n=600, seed=0):
    """Samples shaped like `tracking_samples`' whose crops and hand both worsen with the error (cm)."""
    rng = np.random.default_rng(seed)
    err = rng.uniform(0.0, 10.0, n)
    X = np.clip(1.0 - err[:, None] / 10.0 + 0.1 * rng.normal(size=(n, len(FEATURES))), 0.01, 1.0)
    H = hand_features(2.0 + 0.5 * err + rng.normal(size=n), None, 3.0 * err)
    S = {"X": X, "hand": H, "score": np.clip(1.0 - err / 8.0, 0.01, 1.0), "hand_lost": err > 9.5}
    return err, {**S, "diverged": err > 5.0}


def test_fitted_divergence_model_separates_diverged_updates():
    from kinefuse.tracktools.calibrate import fit_diverged

    err, S = _tracking_like_samples()
    model, info = fit_diverged(S, ok=0.9)
    assert info["auroc"] > 0.9 and info["lost_precision"] > 0.8 and info["lost_recall"] > 0.8
    p = model.p(S["X"], S["hand"])
    assert (p[err > 7.0] >= model.threshold).mean() > 0.9 and (p[err < 3.0] >= model.threshold).mean() < 0.1


def test_no_divergence_model_without_diverged_updates():
    from kinefuse.tracktools.calibrate import MIN_DIVERGED, fit_diverged

    err, S = _tracking_like_samples()
    S["diverged"] = err > 9.99  # (almost) never
    assert S["diverged"].sum() < MIN_DIVERGED
    model, info = fit_diverged(S, ok=0.9)
    assert model is None and "no divergence model" in info["skipped"]


@pytest.mark.slow
def test_the_shipped_divergence_model_reads_the_pose_against_the_fingertips(sim):
    """The shipped calibration's divergence model: with the same crop features, a pose 4 cm off along the palm
    normal is likelier diverged than the true pose; the score is the crop features' either way."""
    from kinefuse.track.pretrained import pretrained

    frames, T_cam_palm, _, _ = sim
    fr = frames[1]
    trk = Tracker.from_run(pretrained("kinefuse-cpu"), K=fr["K"], T_cam_palm=T_cam_palm)
    assert trk.calibration.diverged is not None
    rec = record_of(fr)
    trk._frame = trk._hand_frame(rec, trk._fingertips(rec))
    off = fr["T_cam_obj"].copy()
    off[:3, 3] += T_cam_palm[:3, :3] @ np.array([0.0, 0.0, 0.04])
    f = np.full((1, len(FEATURES)), 0.8)
    (s_true, d_true, _), (s_off, d_off, _) = (trk._assess(T[None], f) for T in (fr["T_cam_obj"], off))
    assert s_off == s_true and d_off > d_true


def test_hand_motion_is_the_fingertips_rigid_motion():
    from kinefuse.geometry.rot3 import rotvec_to_matrix
    from kinefuse.track.tracker import hand_motion

    rng = np.random.default_rng(0)
    tips = rng.normal(size=(4, 3)) * 0.05
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = rotvec_to_matrix(np.array([0.1, -0.2, 0.05])), [0.01, 0.0, -0.02]
    np.testing.assert_allclose(hand_motion(tips, tips @ M[:3, :3].T + M[:3, 3]), M, atol=1e-12)
    np.testing.assert_allclose(hand_motion(tips, tips), np.eye(4), atol=1e-12)


@pytest.mark.slow
def test_each_update_starts_where_the_hand_carried_the_estimate(sim, monkeypatch):
    """With hand_motion (the default) an update refines from the last estimate moved by the fingertips'
    rigid motion since the last update; without it, or without a haptic record, from the last estimate."""
    import kinefuse.track.tracker as tracker_module
    from kinefuse.track.handcheck import fingertips_cam
    from kinefuse.track.tracker import hand_motion

    frames, T_cam_palm, run, cal = sim
    starts, step = [], tracker_module.refine_step
    monkeypatch.setattr(
        tracker_module,
        "refine_step",
        lambda m, r, d, K, T, *a, **k: starts.append(T) or step(m, r, d, K, T, *a, **k),
    )
    r0, r1 = record_of(frames[0]), record_of(frames[1])
    r1 = dataclasses.replace(r1, joint_pos=r1.joint_pos + 0.05)  # the fingers moved
    for motion, second in ((True, r1), (False, r1), (True, None)):
        trk = Tracker.from_run(
            run,
            K=frames[0]["K"],
            T_cam_palm=T_cam_palm,
            calibration=cal,
            config=TrackerConfig(hand_motion=motion),
        )
        assert trk.hand_motion is motion
        trk.reset(frames[0]["T_cam_obj"])
        T0 = trk.update(frames[0]["rgb"], frames[0]["depth"], r0, 0.0).T_cam_obj
        starts.clear()
        trk.update(frames[1]["rgb"], frames[1]["depth"], second, 1 / 30)
        tips = [fingertips_cam(trk.hand, r.joint_pos, T_cam_palm) for r in (r0, r1)]
        carried = hand_motion(*tips) @ T0
        assert np.abs(carried - T0).max() > 1e-3  # the test moves the hand measurably
        np.testing.assert_allclose(starts[0], carried if motion and second is not None else T0, atol=1e-12)


def test_carry_measures_the_true_pose_carried_by_the_fingertips_and_held(tiny_data, monkeypatch):
    """`kinefuse measure --carry`: per horizon, the held pose's errors are the tool's true
    motion over the horizon; horizons longer than the episodes are left out."""
    from kinefuse.data.dataset import FrameDataset
    from kinefuse.data.io import EpisodeReader
    from kinefuse.geometry.metrics import position_error_cm
    from kinefuse.tracktools import measure

    monkeypatch.setattr(measure, "CARRY_HORIZONS", (3, 50))
    out = measure.carry("kinefuse-cpu", tiny_data, "val", log=lambda *a: None)
    assert out["episodes"] == 1 and list(out["horizons"]) == ["3"]
    row = out["horizons"]["3"]
    ep = FrameDataset(tiny_data, split="val").episodes[0]
    with EpisodeReader(ep["path"]) as r:
        G = r.lowdim()["T_cam_obj"]
    starts = range(0, len(G) - 3, measure.CARRY_EVERY)
    assert row["held"]["n"] == row["carried"]["n"] == len(starts)
    want = np.mean([position_error_cm(G[t], G[t + 3]) for t in starts])
    assert row["held"]["pos_cm"] == pytest.approx(want)
    assert np.isfinite(row["carried"]["pos_cm"]) and np.isfinite(row["carried"]["axis_deg"])


def test_status_with_the_flip_bound():
    """An estimate turned end for end against the grasp (its long axis more than `flip_min_deg` from the
    grasp prior) is "lost" whatever its score and worth re-registering; within the bound, or without one, the
    other rules decide."""
    cal = dataclasses.replace(DEFAULT_CALIBRATION, palm_axis=[0.0, 1.0, 0.0], flip_min_deg=135.0)
    j = StatusJudge(cal)
    assert j.flipped(150.0) and not j.flipped(120.0) and not j.flipped(None)
    assert j.status(0.95, None, None, None, 150.0) == "lost" and j.suspect(0.95, None, None, None, 150.0)
    assert j.status(0.0, 2.0, None, None, 150.0) == "lost"  # no visual evidence, but the grasp says so
    assert j.status(0.95, None, None, None, 120.0) == "ok" and not j.suspect(0.95, None, None, None, 120.0)
    assert j.contradicted(None, None, 150.0) and j.hand_lost(None, None, 150.0)
    assert StatusJudge(DEFAULT).status(0.95, None, None, None, 179.0) == "ok"  # no bound: not consulted


def test_flip_bound_round_trip_and_validation(tmp_path):
    cal = dataclasses.replace(DEFAULT_CALIBRATION, palm_axis=[0.0, 1.0, 0.0], flip_min_deg=135.0)
    save_calibration(tmp_path, cal)
    assert load_calibration(tmp_path).flip_min_deg == 135.0
    for bad in (45.0, 200.0, float("nan")):
        with pytest.raises(InputError, match="flip_min_deg"):
            Calibration(weights=[0.0] * 6, bias=0.0, palm_axis=[0.0, 1.0, 0.0], flip_min_deg=bad)
    with pytest.raises(InputError, match="flip_min_deg: needs the grasp prior"):
        Calibration(weights=[0.0] * 6, bias=0.0, flip_min_deg=135.0)


def test_calibration_turns_the_flip_rule_on_only_where_true_poses_pass_it(tiny_data):
    from kinefuse.data.dataset import FrameDataset
    from kinefuse.tracktools.calibrate import FLIP_MIN_DEG, flip_bound, palm_axis_prior

    eps = FrameDataset(tiny_data, split="val").episodes
    prior, _ = palm_axis_prior(eps)
    bound, worst = flip_bound(eps, prior)
    assert bound == FLIP_MIN_DEG == 135.0 and worst < 90.0
    bound, worst = flip_bound(eps, -np.asarray(prior))  # a prior the wrong way round: the truth fails it
    assert bound is None and worst > 135.0
    assert flip_bound(eps, None) == (None, None)


@pytest.mark.slow
def test_an_estimate_turned_end_for_end_is_lost_and_recovered(sim):
    """The true pose turned end for end about its centre: the same silhouette, so the score may say "ok";
    the grasp says "lost" (the note names the angle), and recovery brings the right way round back."""
    frames, T_cam_palm, run, cal = sim
    fr = frames[1]
    cal = dataclasses.replace(cal, flip_min_deg=135.0)
    assert cal.palm_axis is not None
    out = {}
    for recovery in (False, True):
        trk = Tracker.from_run(
            run, K=fr["K"], T_cam_palm=T_cam_palm, calibration=cal, config=TrackerConfig(recovery=recovery)
        )
        trk.reset(frames[0]["T_cam_obj"])
        trk.update(frames[0]["rgb"], frames[0]["depth"], record_of(frames[0]), 0.0)
        axis = fr["T_cam_obj"][:3, :3] @ np.asarray(trk.tool.axis)
        normal = np.cross(axis, [0.0, 0.0, 1.0])
        normal /= np.linalg.norm(normal)
        flip = np.eye(4)
        flip[:3, :3] = 2.0 * np.outer(normal, normal) - np.eye(3)  # 180 deg about a normal to the axis
        T = flip @ fr["T_cam_obj"]
        T[:3, 3] = fr["T_cam_obj"][:3, 3]
        trk.T = T
        out[recovery] = trk.update(fr["rgb"], fr["depth"], record_of(fr), 1 / 30)
    assert out[False].status == "lost" and "from the grasp" in out[False].note, out[False].note
    assert out[True].note == "recovered" and out[True].status != "lost", out[True].note
    est = out[True].T_cam_obj[:3, :3] @ np.asarray(trk.tool.axis)
    assert est @ (fr["T_cam_obj"][:3, :3] @ np.asarray(trk.tool.axis)) > np.cos(np.radians(20.0))
