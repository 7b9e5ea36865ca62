import json

import numpy as np
import pytest

from kinefuse.cli.main import main
from kinefuse.data.dataset import FrameDataset
from kinefuse.errors import InputError
from kinefuse.eval import evaluate as ev
from kinefuse.hand import load_hand
from kinefuse.models.checkpoint import load_run
from kinefuse.objects import get_tool
from kinefuse.track.config import TrackerConfig


def test_occlusion_reaches_the_model_and_is_identical_across_models(tiny_data, monkeypatch):
    from kinefuse.eval.sequential import track_sequence
    from kinefuse.track.tracker import TrackResult

    seen = []

    def spy_track(model, frames, tool, hand, **options):
        def step(frame, T_hyp):
            seen.append(frame["depth"].copy())
            return frame["T_cam_obj"]  # an oracle

        res = track_sequence(step, frames, tool.model_points, tool.symmetry, tool.axis)
        return res, [TrackResult(T, [T], {}, "ok") for T in res.T_est]

    monkeypatch.setattr(ev, "_track", spy_track)
    frames = FrameDataset(tiny_data, split="test")
    tool = get_tool("pencil")
    res = ev.sequential(None, frames.episodes, tool, ratios=(0.0, 0.5))
    assert res["0.0"]["pos_cm"] == 0 and res["0.5"]["adds_auc"] == 100.0
    assert res["0.0"]["lost_recall"] is None and res["0.0"]["lost_precision"] is None  # nothing diverged
    clean, occluded = seen[:8], seen[8:]
    assert all((o == 0).sum() > (c == 0).sum() for c, o in zip(clean, occluded, strict=True))
    seen.clear()
    ev.sequential(None, frames.episodes, tool, ratios=(0.5,))
    assert all(np.array_equal(a, b) for a, b in zip(seen, occluded, strict=True))
    monkeypatch.setattr(ev, "_step_fn", lambda *a, **k: lambda frame, T_hyp: frame["T_cam_obj"])
    pf = ev.perframe(None, frames, tool, ratios=(0.0,), n_frames=3)
    assert pf["0.0"]["n"] == 3 and pf["0.0"]["add_cm"] == 0


@pytest.mark.slow
def test_the_tracker_and_the_evaluation_take_identical_steps(tiny_data, tiny_run):
    """Issue 17: the sequential evaluation, a Tracker driven as a robot program drives it, and the per-frame
    evaluation's step chained open loop give the same poses, bit for bit, on the same occluded frames (one
    step function, `kinefuse.track.step.refine_step`, with the keep-previous rule and the 5 cm jump guard)."""
    from kinefuse.data.augment import occluded_frames
    from kinefuse.eval.sequential import track_sequence
    from kinefuse.track.confidence import DEFAULT_CALIBRATION
    from kinefuse.track.tracker import Tracker
    from kinefuse.tracktools.offline import record_of

    model, config = load_run(tiny_run)
    tool = get_tool(config["tool"])
    ep = FrameDataset(tiny_data, split="test").episodes[0]
    frames = list(occluded_frames(ev.episode_frames(ep["path"]), 0.5, ev.EVAL_SEED, 0))
    seq, results = ev.track_episode(model, frames, tool, calibration=DEFAULT_CALIBRATION, hand=load_hand())
    trk = Tracker(
        model,
        tool,
        K=frames[0]["K"],
        calibration=DEFAULT_CALIBRATION,
        config=TrackerConfig(recovery=False, fold_batchnorm=False),
    )
    trk.reset(frames[0]["T_cam_obj"])
    by_hand = np.stack(
        [trk.update(f["rgb"], f["depth"], record_of(f), t / 30).T_cam_obj for t, f in enumerate(frames)]
    )
    chained = track_sequence(ev._step_fn(model, tool), frames, tool.model_points, tool.symmetry, tool.axis)
    assert np.array_equal(seq.T_est, by_hand) and np.array_equal(seq.T_est, chained.T_est)
    assert len(results) == len(frames) and all(r.status in ("ok", "uncertain", "lost") for r in results)
    # each step from the same hypothesis, not only along the chain: the true pose and one 3 cm / 0 deg off
    step = ev._step_fn(model, tool)
    off = frames[3]["T_cam_obj"].copy()
    off[0, 3] += 0.03
    for T_hyp in (frames[3]["T_cam_obj"], off):
        trk.reset(frames[0]["T_cam_obj"])
        for t, f in enumerate(frames[:3]):  # the haptic window of frame 3 holds frames 0-3
            trk.update(f["rgb"], f["depth"], record_of(f), t / 30)
        trk.T = np.array(T_hyp, dtype=np.float64)
        out = trk.update(frames[3]["rgb"], frames[3]["depth"], record_of(frames[3]), 3 / 30)
        assert np.array_equal(out.T_cam_obj, step(frames[3], T_hyp))


@pytest.mark.slow
def test_sequential_with_registration_and_recovery(tiny_data, tiny_run, capsys):
    rc = main(
        [
            "evaluate",
            "--run",
            str(tiny_run),
            "--data",
            str(tiny_data),
            "--mode",
            "sequential",
            "--occlusion",
            "0.5",
            "--init",
            "register",
            "--recovery",
            "--hand-motion",
            "--json",
        ]
    )
    assert rc == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    m = out["results"]["0.5"]
    assert out["init"] == "register" and out["recovery"] is True and out["hand_motion"] is True
    assert 0.0 <= m["register_success"] <= 1.0 and m["register_ms"] > 0 and m["registrations"] >= 1
    assert len(m["register_adds_cm"]) == 1 and m["n"] == 8
    assert 0.0 <= m["diverged_frames_share"] <= 1.0 and abs(sum(m["status_share"].values()) - 1) < 1e-9
    for k in ("lost_precision", "lost_recall"):
        assert m[k] is None or 0.0 <= m[k] <= 1.0
    assert m["diverged_frames"] == round(m["diverged_frames_share"] * m["n"])
    assert sum(m["diverged_by_status"].values()) == m["diverged_frames"] >= m["diverged_no_evidence"]
    assert 0 <= m["diverged_events_flagged"] <= m["diverged_events"] <= m["diverged_frames"]
    assert "reg ok" in cap.err and "lost R" in cap.err and "caught" in cap.err
    # what the status promises: computed with recovery on as off
    for k in ("ok_precision", "diverged_not_ok", "events_caught", "false_lost"):
        assert m[k] is None or 0.0 <= m[k] <= 1.0
    assert 0 <= m["loss_events_caught"] <= m["loss_events"] <= m["diverged_events"]
    assert "ok prec" in cap.err and "div not ok" in cap.err and "false lost" in cap.err
    assert (
        main(
            ["evaluate", "--run", str(tiny_run), "--data", str(tiny_data), "--mode", "perframe", "--recovery"]
        )
        == 2
    )
    assert "--recovery: only with --mode sequential" in capsys.readouterr().err
    perframe = ["evaluate", "--run", str(tiny_run), "--data", str(tiny_data), "--mode", "perframe"]
    assert main([*perframe, "--hand-motion"]) == 2
    assert "--hand-motion: only with --mode sequential" in capsys.readouterr().err


def test_sequential_hands_the_hand_motion_to_the_tracker(tiny_data, monkeypatch):
    """`sequential(hand_motion=...)` reaches the Tracker of every episode; off by default (the paper's)."""
    from kinefuse.track import tracker as tracker_module

    seen = []
    init = tracker_module.Tracker.__init__

    def spy(self, *a, config=None, **k):
        seen.append(config.hand_motion)
        init(self, *a, config=config, **k)

    monkeypatch.setattr(tracker_module.Tracker, "__init__", spy)
    from kinefuse.models.factory import make_model

    model = make_model("vonly", "smoke")
    episodes = FrameDataset(tiny_data, split="test").episodes
    for motion in (False, True):
        kw = {"hand_motion": True} if motion else {}
        ev.sequential(model, episodes, get_tool("pencil"), ratios=(0.0,), max_frames=2, **kw)
    assert seen == [False, True]


def test_loss_summary_counts_where_the_diverged_frames_are():
    """Status "lost" against divergence (5 cm / 45 deg), and the diverged frames per reported status: an
    "ok" flip, a blind drift (score 0, "uncertain") and a caught divergence each land in their column."""
    from kinefuse.eval.sequential import SequenceResult
    from kinefuse.track.tracker import TrackResult

    pos = np.array([0.5, 6.0, 7.0, 1.0, 0.5, 0.2])
    axis = np.array([2.0, 10.0, 10.0, 60.0, 3.0, 170.0])
    status = ["ok", "uncertain", "lost", "uncertain", "lost", "ok"]
    score = [0.9, 0.0, 0.3, 0.2, 0.4, 0.95]
    T = np.broadcast_to(np.eye(4), (6, 4, 4))
    z = np.zeros(6)
    seq = SequenceResult(T, T, pos, z, z, z, 1, axis_deg=axis, roll_deg=z)
    log = [TrackResult(np.eye(4), [], {}, st, None, sc) for st, sc in zip(status, score, strict=True)]
    m = ev._loss_summary([seq], [log], get_tool("pencil"), "truth")
    assert m["diverged_frames"] == 4 and m["lost_frames"] == 2
    assert m["diverged_by_status"] == {"ok": 1, "uncertain": 2, "lost": 1} and m["diverged_no_evidence"] == 1
    assert m["lost_precision"] == 0.5 and m["lost_recall"] == 0.25
    assert m["diverged_events"] == 2 and m["diverged_events_flagged"] == 1  # frames 1-3 (caught) and 5
    assert ev.true_runs(np.array([1, 1, 0, 1, 0, 0, 1], bool)) == [(0, 2), (3, 4), (6, 7)]
    assert ev.true_runs([]) == []


def test_evaluate_cli_on_a_trained_run(tiny_data, tiny_run, capsys):
    rc = main(
        [
            "evaluate",
            "--run",
            str(tiny_run),
            "--data",
            str(tiny_data),
            "--mode",
            "perframe",
            "--occlusion",
            "0,0.5",
            "--frames",
            "2",
            "--json",
        ]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["results"]) == {"hypothesis", "0.0", "0.5"} and out["encoder"] == "kinefuse"
    assert out["results"]["hypothesis"]["add_cm"] > 0  # unrefined hypotheses are perturbed by 2-10 mm
    assert all(np.isfinite(v["add_cm"]) for v in out["results"].values())


def test_bad_evaluate_input(tiny_data, tmp_path, capsys):
    assert main(["evaluate", "--run", str(tmp_path), "--data", str(tiny_data), "--mode", "perframe"]) == 2
    assert "not a run folder" in capsys.readouterr().err
    with pytest.raises(InputError, match="ratios"):
        from kinefuse.cli.evaluate import _ratios

        _ratios("0,1.5")


@pytest.mark.slow
def test_components_separate_the_rotation_and_translation_of_one_refinement(tiny_data, tiny_run, capsys):
    model, config = load_run(tiny_run)
    tool = get_tool(config["tool"])
    res = ev.perframe_components(model, FrameDataset(tiny_data, split="val"), tool, n_frames=3)
    assert set(res) == {
        "hypothesis",
        "refined",
        "rotation_inverted",
        "rotation_object_frame",
        "translation_only",
    }
    # translation-only keeps the hypothesis rotation and takes the refined translation
    assert res["translation_only"]["ang_deg"] == pytest.approx(res["hypothesis"]["ang_deg"])
    assert res["translation_only"]["pos_cm"] == pytest.approx(res["refined"]["pos_cm"])
    for k in ("rotation_inverted", "rotation_object_frame"):
        assert res[k]["pos_cm"] == pytest.approx(res["refined"]["pos_cm"])
    rc = main(
        [
            "evaluate",
            "--run",
            str(tiny_run),
            "--data",
            str(tiny_data),
            "--mode",
            "components",
            "--split",
            "val",
            "--frames",
            "2",
            "--json",
        ]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["mode"] == "components" and "translation_only" in out["results"]


@pytest.mark.slow
def test_sequential_tracking_with_one_iteration_per_update(tiny_data, tiny_run, capsys):
    """`--iterations 1` (camera rate): each update refines once, from the previous estimate; a per-frame
    mode refuses the flag."""
    from dataclasses import asdict

    from kinefuse.cli.main import main
    from kinefuse.track.confidence import DEFAULT_CALIBRATION, Calibration

    model, config = load_run(tiny_run)
    tool = get_tool(config["tool"])
    ep = FrameDataset(tiny_data, split="test").episodes[0]
    frames = list(ev.episode_frames(ep["path"]))
    one, r1 = ev.track_episode(
        model, frames, tool, calibration=DEFAULT_CALIBRATION, hand=load_hand(), iterations=1
    )
    two, r2 = ev.track_episode(model, frames, tool, calibration=DEFAULT_CALIBRATION, hand=load_hand())
    assert {len(r.iterations) for r in r1} == {1} and {len(r.iterations) for r in r2} == {2}
    assert np.array_equal(r1[0].iterations[0], r2[0].iterations[0])  # the same first pass
    assert not np.array_equal(one.T_est, two.T_est)
    fitted = Calibration(**{**asdict(DEFAULT_CALIBRATION), "iterations": 1})
    res = ev.sequential(model, [ep], tool, (0.0,), calibration=fitted, hand=load_hand(), max_frames=2)
    assert res["0.0"]["iterations"] == 1  # None: the passes the calibration was fitted for
    res = ev.sequential(model, [ep], tool, (0.0,), calibration=DEFAULT_CALIBRATION, max_frames=2)
    assert res["0.0"]["iterations"] == 2  # uncalibrated: the paper's
    args = ["evaluate", "--run", str(tiny_run), "--data", str(tiny_data), "--occlusion", "0"]
    assert main([*args, "--mode", "perframe", "--iterations", "1"]) == 2
    assert "--iterations: only with --mode sequential" in capsys.readouterr().err
    assert main([*args, "--mode", "sequential", "--iterations", "0"]) == 2
    assert "--iterations 0: expected an integer >= 1" in capsys.readouterr().err


@pytest.mark.slow
def test_sequential_runtime_flag(tiny_data, tiny_run, capsys):
    """`--runtime onnx` tracks with ONNX Runtime (the same poses to float32 rounding, reported in the
    results); torch, the exact network of the documented figures, stays the default; the per-frame modes
    refuse it."""
    from kinefuse.models.runtime import onnx_available

    args = ["evaluate", "--run", str(tiny_run), "--data", str(tiny_data), "--occlusion", "0"]
    assert main([*args, "--mode", "perframe", "--runtime", "onnx"]) == 2
    assert "--runtime: only with --mode sequential" in capsys.readouterr().err
    if not onnx_available():
        pytest.skip("onnx / onnxruntime not installed")
    model, config = load_run(tiny_run)
    tool = get_tool(config["tool"])
    ep = FrameDataset(tiny_data, split="test").episodes[0]
    res = {
        rt: ev.sequential(model, [ep], tool, (0.0,), hand=load_hand(), max_frames=4, **kw)["0.0"]
        for rt, kw in (("torch", {}), ("onnx", {"runtime": "onnx"}))
    }
    assert res["torch"]["runtime"] == "torch" and res["onnx"]["runtime"] == "onnx"
    np.testing.assert_allclose(res["onnx"]["curve_pos_cm"], res["torch"]["curve_pos_cm"], atol=1e-3)
    assert main([*args, "--mode", "sequential", "--runtime", "onnx", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["runtime"] == "onnx" and out["results"]["0.0"]["runtime"] == "onnx"


def test_the_table_names_what_each_angle_is(tiny_run, tiny_data, capsys):
    """The error columns in `kinefuse demo`'s words: position, long axis (what matters for a slender tool),
    roll (hard to see) and geodesic, with a line that says so above them."""
    from kinefuse.cli.main import main

    argv = ["evaluate", "--run", str(tiny_run), "--data", str(tiny_data), "--mode", "perframe"]
    assert main([*argv, "--frames", "1", "--occlusion", "0"]) == 0
    err = capsys.readouterr().err.splitlines()
    head = next(i for i, line in enumerate(err) if line.lstrip().startswith("occl."))
    assert err[head].split()[1:9] == ["pos", "err", "(cm)", "long", "axis", "(deg)", "roll", "(deg)"]
    assert "geodesic (deg)" in err[head] and "matters for a slender tool" in err[head - 1]
    assert len(err[head + 1].split()) == 8  # the ratio and one value per column
