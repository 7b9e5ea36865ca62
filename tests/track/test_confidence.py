"""Tracking confidence, registration and recovery (issue 14): score and status per update, calibration files,
reset(None), re-registration after a loss."""

import json
import warnings

import numpy as np
import pytest

from kinefuse.data.dataset import FrameDataset, episode_frames
from kinefuse.errors import InputError
from kinefuse.geometry.metrics import axis_error_deg, position_error_cm
from kinefuse.track.confidence import (
    CALIBRATION_FILE,
    DEFAULT_CALIBRATION,
    FEATURES,
    STATUSES,
    Calibration,
    CalibrationWarning,
    auroc,
    fit_logistic,
    load_calibration,
    save_calibration,
)
from kinefuse.track.config import TrackerConfig
from kinefuse.track.status import StatusJudge
from kinefuse.track.tracker import Tracker
from kinefuse.tracktools.offline import record_of


@pytest.fixture(scope="module")
def tiny(tiny_data, tiny_run):
    ep = FrameDataset(tiny_data, split="test").episodes[0]
    return tiny_run, list(episode_frames(ep["path"]))


@pytest.fixture(scope="module")
def sim_frames():
    """Three clean 640x480 frames of a simulated episode (the shipped checkpoints' size) and T_cam_palm."""
    from kinefuse.sim.config import EpisodeConfig
    from kinefuse.sim.episode import simulate_episode
    from kinefuse.tracktools.demo import frames_of

    arrays, _ = simulate_episode(EpisodeConfig(frames=3), seed=5)
    return frames_of(arrays), arrays["T_cam_palm"]


@pytest.fixture(scope="module")
def shipped():
    """The shipped V-only checkpoint with its calibration (or the default one, while none is shipped)."""
    from kinefuse.models.checkpoint import load_run
    from kinefuse.track.pretrained import pretrained

    run = pretrained("vonly-cpu")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CalibrationWarning)
        cal = load_calibration(run)
    return load_run(run)[0], cal


def _within(T, G, tool, pos_cm=2.0, axis_deg=20.0):
    return (
        position_error_cm(T[None], G[None])[0] <= pos_cm
        and axis_error_deg(T[None], G[None], tool.axis)[0] <= axis_deg
    )


def test_calibration_file_round_trip(tmp_path):
    cal = Calibration(
        weights=[1.0, 2, 3, 4, 5, 6], bias=-2.5, ok=0.7, lost=0.2, info={"auroc": 0.9}, palm_axis=[0, 2.0, 0]
    )
    assert cal.palm_axis == [0.0, 1.0, 0.0]  # normalised
    path = save_calibration(tmp_path, cal)
    assert path == tmp_path / CALIBRATION_FILE
    back = load_calibration(tmp_path)
    assert (back.weights, back.bias, back.ok, back.lost, back.info) == (cal.weights, -2.5, 0.7, 0.2, cal.info)
    assert back.palm_axis == [0.0, 1.0, 0.0]
    assert back.source == str(path)
    f = np.array([[1.0] * len(FEATURES), [0.0] * len(FEATURES)])
    assert np.allclose(back.score(f), cal.score(f))


@pytest.mark.slow
def test_tracker_refines_as_many_passes_as_its_calibration_was_fitted_for(tiny, tmp_path):
    """A calibration knows the refinement passes of the tracks it was fitted on; the tracker defaults to
    them (the paper's 2 without), and another count is allowed with a CalibrationWarning."""
    run, frames = tiny
    K = frames[0]["K"]
    one = Calibration(weights=[0.5] * len(FEATURES), bias=-1.0, iterations=1)
    save_calibration(tmp_path, one)
    assert load_calibration(tmp_path).iterations == 1
    legacy = json.loads((tmp_path / CALIBRATION_FILE).read_text())
    legacy.pop("iterations")
    legacy["info"] = {"iterations": 3}  # written before the field: info kept the count
    (tmp_path / CALIBRATION_FILE).write_text(json.dumps(legacy))
    assert load_calibration(tmp_path).iterations == 3
    with pytest.raises(InputError, match="calibration iterations"):
        Calibration(weights=[0.5] * len(FEATURES), bias=-1.0, iterations=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibrationWarning)
        assert Tracker.from_run(run, K=K, calibration=one).iterations == 1
        assert Tracker.from_run(run, K=K, calibration=DEFAULT_CALIBRATION).iterations == 2
        assert (
            Tracker.from_run(
                run, K=K, calibration=DEFAULT_CALIBRATION, config=TrackerConfig(iterations=1)
            ).iterations
            == 1
        )
    with pytest.warns(CalibrationWarning, match="calibrated for 1 refinement pass"):
        trk = Tracker.from_run(run, K=K, calibration=one, config=TrackerConfig(iterations=2))
    trk.reset(frames[0]["T_cam_obj"])
    assert len(trk.update(frames[0]["rgb"], frames[0]["depth"], record_of(frames[0]), 0.0).iterations) == 2


def test_missing_calibration_warns_and_falls_back_to_the_defaults(tmp_path):
    with pytest.warns(CalibrationWarning, match="default"):
        cal = load_calibration(tmp_path)
    assert cal.source == "default" and (cal.ok, cal.lost) == (
        DEFAULT_CALIBRATION.ok,
        DEFAULT_CALIBRATION.lost,
    )
    with pytest.warns(CalibrationWarning):
        load_calibration(None)


def test_unreadable_or_invalid_calibration_is_an_input_error(tmp_path):
    (tmp_path / CALIBRATION_FILE).write_text("{not json")
    with pytest.raises(InputError, match=CALIBRATION_FILE):
        load_calibration(tmp_path)
    (tmp_path / CALIBRATION_FILE).write_text(json.dumps({"format": "something else"}))
    with pytest.raises(InputError, match="unreadable"):
        load_calibration(tmp_path)
    with pytest.raises(InputError, match="thresholds"):
        Calibration(weights=[0.0] * len(FEATURES), bias=0.0, ok=0.2, lost=0.5)
    with pytest.raises(InputError, match="weights"):
        Calibration(weights=[0.0], bias=0.0)
    with pytest.raises(InputError, match="palm_axis"):
        Calibration(weights=[0.0] * len(FEATURES), bias=0.0, palm_axis=[0.0, 0.0, 0.0])


def test_status_bands_and_no_depth_evidence_scores_zero():
    cal = Calibration(weights=[0.0] * len(FEATURES), bias=10.0, ok=0.6, lost=0.3)
    j = StatusJudge(cal)
    assert [j.status(s) for s in (0.9, 0.6, 0.45, 0.29, 0.0)] == ["ok", "ok", "uncertain", "lost", "lost"]
    f = np.ones(len(FEATURES))
    assert cal.score(f) > 0.99
    f[FEATURES.index("sil_fit")] = 0.0  # no depth agreement anywhere on the silhouette
    assert cal.score(f) == 0.0


def test_logistic_fit_and_auroc():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(400, 2))
    y = X[:, 0] + 0.3 * rng.normal(size=400) > 0
    w, b = fit_logistic(X, y)
    assert w[0] > 1.0 and abs(w[1]) < 0.5
    s = X @ w + b
    assert auroc(s[y], s[~y]) > 0.9 and auroc(np.array([1.0]), np.array([1.0])) == 0.5


@pytest.mark.slow
def test_all_zero_depth_frame_is_lost_and_recovery_is_tried(tiny):
    run, frames = tiny
    fr = frames[0]
    trk = Tracker.from_run(run, K=fr["K"], calibration=DEFAULT_CALIBRATION)
    trk.reset(fr["T_cam_obj"])
    out = trk.update(fr["rgb"], np.zeros_like(fr["depth"]), record_of(fr), 0.0)
    assert out.status == "lost" and out.score == 0.0
    assert "recovery failed" in out.note and out.timings_ms["register"] > 0  # seeded with the reset pose
    assert np.all(np.isfinite(out.T_cam_obj))


@pytest.mark.slow
def test_tool_far_off_the_image_is_lost(tiny):
    run, frames = tiny
    fr = frames[0]
    trk = Tracker.from_run(
        run, K=fr["K"], calibration=DEFAULT_CALIBRATION, config=TrackerConfig(recovery=False)
    )
    T = fr["T_cam_obj"].copy()
    T[:3, 3] = [100.0, 0.0, 1.0]  # 100 m to the side
    trk.reset(T)
    out = trk.update(fr["rgb"], fr["depth"], record_of(fr), 0.0)
    assert out.status == "lost" and out.score == 0.0 and "register" not in out.timings_ms


@pytest.mark.slow
def test_every_update_has_a_score_and_a_status(tiny):
    run, frames = tiny
    trk = Tracker.from_run(run, K=frames[0]["K"], calibration=DEFAULT_CALIBRATION)
    trk.reset(frames[0]["T_cam_obj"])
    for t, fr in enumerate(frames[:3]):
        out = trk.update(fr["rgb"], fr["depth"], record_of(fr), t / 30)
        assert out.status in STATUSES and 0.0 <= out.score <= 1.0 and out.timings_ms["score"] >= 0


@pytest.mark.slow
def test_reset_none_needs_the_hand_eye_transform_and_a_haptic_record(tiny):
    run, frames = tiny
    fr = frames[0]
    with pytest.raises(InputError, match="T_cam_palm"):
        Tracker.from_run(run, K=fr["K"], calibration=DEFAULT_CALIBRATION).reset(None)
    trk = Tracker.from_run(run, K=fr["K"], T_cam_palm=np.eye(4), calibration=DEFAULT_CALIBRATION)
    trk.reset(None)
    with pytest.raises(InputError, match="haptics"):
        trk.update(fr["rgb"], fr["depth"], None, 0.0)


@pytest.mark.slow
def test_from_run_reads_the_runs_calibration(tiny, tmp_path):
    import shutil

    run, frames = tiny
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    save_calibration(copy, Calibration(weights=[0.5] * len(FEATURES), bias=-1.0, ok=0.8, lost=0.1))
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibrationWarning)  # a calibrated run does not warn
        trk = Tracker.from_run(copy, K=frames[0]["K"])
    assert trk.calibration.ok == 0.8 and trk.calibration.source.endswith(CALIBRATION_FILE)
    with pytest.warns(CalibrationWarning):
        Tracker.from_run(run, K=frames[0]["K"])


@pytest.mark.slow
def test_reset_none_registers_the_first_pose(sim_frames, shipped):
    frames, T_cam_palm = sim_frames
    model, cal = shipped
    fr = frames[0]
    trk = Tracker(model, "pencil", K=fr["K"], T_cam_palm=T_cam_palm, calibration=cal)
    trk.reset(None)
    out = trk.update(fr["rgb"], fr["depth"], record_of(fr), 0.0)
    assert out.note == "registered" and out.timings_ms["register"] > 0
    assert _within(out.T_cam_obj, fr["T_cam_obj"], trk.tool), (out.T_cam_obj, fr["T_cam_obj"])
    nxt = trk.update(frames[1]["rgb"], frames[1]["depth"], record_of(frames[1]), 1 / 30)
    assert nxt.note == "" and _within(nxt.T_cam_obj, frames[1]["T_cam_obj"], trk.tool)


@pytest.mark.slow
def test_recovery_after_an_injected_loss(sim_frames, shipped):
    """Five centimetres and 45 degrees off after a good frame: the update is lost, re-registration (seeded
    with the last ok pose and the fingertips) brings the estimate back; without recovery it stays lost."""
    from kinefuse.geometry.se3 import perturb_pose

    frames, T_cam_palm = sim_frames
    model, cal = shipped
    if model.cfg.focus != "seg":
        pytest.skip("the shipped checkpoint has no object focus: its score cannot tell this loss")
    poses = {}
    for recovery in (True, False):
        trk = Tracker(
            model,
            "pencil",
            K=frames[0]["K"],
            T_cam_palm=T_cam_palm,
            calibration=cal,
            config=TrackerConfig(recovery=recovery),
        )
        trk.reset(frames[0]["T_cam_obj"])
        trk.update(frames[0]["rgb"], frames[0]["depth"], record_of(frames[0]), 0.0)
        import torch

        g = torch.Generator().manual_seed(1)
        trk.T = perturb_pose(torch.as_tensor(frames[1]["T_cam_obj"]), (45.0, 45.0), (0.05, 0.05), g).numpy()
        out = trk.update(frames[1]["rgb"], frames[1]["depth"], record_of(frames[1]), 1 / 30)
        poses[recovery] = out
    assert poses[True].note == "recovered" and poses[True].status != "lost"
    assert _within(poses[True].T_cam_obj, frames[1]["T_cam_obj"], trk.tool)
    assert poses[False].status == "lost" and "register" not in poses[False].timings_ms


@pytest.mark.slow
def test_clean_frames_tracked_from_the_truth_are_ok(sim_frames, shipped):
    frames, T_cam_palm = sim_frames
    model, cal = shipped
    if model.cfg.focus != "seg":
        pytest.skip("the shipped checkpoint has no object focus")
    trk = Tracker(model, "pencil", K=frames[0]["K"], T_cam_palm=T_cam_palm, calibration=cal)
    trk.reset(frames[0]["T_cam_obj"])
    outs = [trk.update(f["rgb"], f["depth"], record_of(f), t / 30) for t, f in enumerate(frames)]
    assert [o.status for o in outs] == ["ok"] * len(frames), [o.score for o in outs]
