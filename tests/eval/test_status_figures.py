"""Issue 33: what the status promises, measured. The four figures of `status_figures` on synthetic errors,
statuses and notes (no ok, nothing diverged, an event at the episode's end, the thresholds' edges), and the
table and JSON of `kinefuse evaluate --mode sequential`."""

import json

import numpy as np
import pytest

from kinefuse.cli.evaluate import status_table
from kinefuse.cli.main import main
from kinefuse.eval import evaluate as ev
from kinefuse.eval.sequential import (
    EVENT_CATCH_UPDATES,
    LOSS_EVENT_MIN_UPDATES,
    STATUS_TARGETS,
    TOLERANCE_AXIS_DEG,
    TOLERANCE_POS_CM,
    event_caught,
    loss_events,
    status_figures,
    within_tolerance,
)
from kinefuse.track.confidence import DIVERGED_AXIS_DEG, DIVERGED_POS_CM, LOST_AXIS_DEG, LOST_POS_CM


def _one(pos, axis, status, notes=None) -> dict:
    """status_figures of one episode."""
    notes = [""] * len(status) if notes is None else notes
    return status_figures([np.asarray(pos, float)], [np.asarray(axis, float)], [status], [notes])


def test_the_thresholds_are_the_confidence_modules():
    assert (TOLERANCE_POS_CM, TOLERANCE_AXIS_DEG) == (LOST_POS_CM, LOST_AXIS_DEG) == (2.0, 20.0)
    assert (DIVERGED_POS_CM, DIVERGED_AXIS_DEG) == (5.0, 45.0)
    assert (LOSS_EVENT_MIN_UPDATES, EVENT_CATCH_UPDATES) == (10, 15)
    assert STATUS_TARGETS["ok_precision"] == (">=", 0.97) and STATUS_TARGETS["false_lost"] == ("<=", 0.02)


def test_ok_precision_is_the_share_of_ok_within_2_cm_and_20_deg_of_long_axis():
    # within, within at both edges, off in position, off in axis only, an uncertain update (not counted)
    pos = [0.5, 2.0, 2.01, 0.1, 9.0]
    axis = [3.0, 20.0, 1.0, 20.5, 90.0]
    m = _one(pos, axis, ["ok", "ok", "ok", "ok", "uncertain"])
    assert m["ok_updates"] == 4 and m["ok_precision"] == 0.5
    assert within_tolerance(np.array([np.nan]), np.array([0.0])).tolist() == [False]  # no truth: never within
    # no "ok" at all: no precision, not 0 and not 1
    none = _one(pos, axis, ["uncertain", "lost", "uncertain", "lost", "lost"])
    assert none["ok_precision"] is None and none["ok_updates"] == 0


def test_diverged_not_ok_counts_uncertain_and_lost_beyond_5_cm_or_45_deg():
    pos = [6.0, 0.1, 5.0, 7.0, 0.2, 0.0]
    axis = [0.0, 46.0, 45.0, 1.0, 170.0, 0.0]  # update 2 is at both edges: not diverged
    m = _one(pos, axis, ["uncertain", "lost", "ok", "ok", "uncertain", "ok"])
    assert m["diverged_not_ok"] == 0.75  # 4 diverged (0, 1, 3, 4), one of them "ok"
    # nothing diverged: None
    calm = _one([0.1, 0.2], [1.0, 2.0], ["ok", "lost"])
    assert calm["diverged_not_ok"] is None and calm["events_caught"] is None and calm["loss_events"] == 0


def test_false_lost_is_the_share_of_lost_within_tolerance():
    pos = [0.1, 0.2, 0.3, 1.9, 3.0]
    axis = [1.0, 1.0, 1.0, 19.0, 1.0]
    m = _one(pos, axis, ["ok", "lost", "ok", "uncertain", "lost"])  # the last "lost" is out of tolerance
    assert m["tolerance_updates"] == 4 and m["false_lost"] == 0.25
    assert _one([3.0], [1.0], ["lost"])["false_lost"] is None  # nothing within tolerance


def test_loss_events_are_runs_of_10_diverged_updates_within_an_episode():
    d = np.zeros(40, bool)
    d[2:11] = True  # 9: too short
    d[15:25] = True  # 10: an event
    d[30:] = True  # 10 to the episode's end: an event
    assert loss_events(d) == [(15, 25), (30, 40)]
    assert loss_events(d, min_updates=9) == [(2, 11), (15, 25), (30, 40)]
    # an event is caught by "lost", or a re-registration that has not diverged, on its first 15 updates
    status, notes = ["ok"] * 40, [""] * 40
    assert not event_caught(status, notes, d, 15)
    status[15 + EVENT_CATCH_UPDATES] = "lost"  # the 16th update: too late
    assert not event_caught(status, notes, d, 15)
    status[15 + EVENT_CATCH_UPDATES - 1] = "lost"
    assert event_caught(status, notes, d, 15)
    assert not event_caught(["lost"] + ["ok"] * 39, [""] * 40, d, 16)  # before the event's start
    ok = ["ok"] * 40
    notes[25] = "recovered on little of the tool: unconfirmed"  # the 11th update, back within: caught
    assert event_caught(ok, notes, d, 15)
    assert not event_caught(ok, ["recovery failed"] * 40, d, 15)  # a failed one does not count
    # a re-registration onto a diverged pose (here the one the event starts with) is the loss, not a catch
    notes = [""] * 40
    notes[15] = notes[20] = "recovered"
    assert not event_caught(ok, notes, d, 15)


def test_events_caught_over_episodes_with_an_event_at_the_end():
    T = 30
    pos_a, pos_b = np.zeros(T), np.zeros(T)
    pos_a[5:16] = 8.0  # episode a: one event (5-16), caught by the recovery that ends it, its 12th update
    notes_a = [""] * T
    notes_a[5] = notes_a[16] = "recovered"  # the first started it (onto a diverged pose)
    pos_b[18:] = 8.0  # episode b: an event of 12 updates lasting to the end, "lost" on its last update
    status_b = ["ok"] * T
    status_b[-1] = "lost"
    axis = np.zeros(T)
    status_a = ["ok"] * 5 + ["uncertain"] * 11 + ["ok"] * 14
    m = status_figures([pos_a, pos_b], [axis, axis], [status_a, status_b], [notes_a, [""] * T])
    assert m["loss_events"] == 2 and m["loss_events_caught"] == 2 and m["events_caught"] == 1.0
    assert m["loss_events_from_recovery"] == 1
    status_b[-1] = "uncertain"  # not caught: an event at the end with no "lost"
    m = status_figures([pos_a, pos_b], [axis, axis], [status_a, status_b], [notes_a, [""] * T])
    assert m["loss_events_caught"] == 1 and m["events_caught"] == 0.5
    # the two episodes' diverged tails and heads do not join into one event across the boundary
    pos_c = np.zeros(T)
    pos_c[:5] = 8.0
    pos_d = np.zeros(T)
    pos_d[-6:] = 8.0
    m = status_figures([pos_d, pos_c], [axis, axis], [["ok"] * T] * 2, [[""] * T] * 2)
    assert m["loss_events"] == 0 and m["diverged_not_ok"] == 0.0
    with pytest.raises(ValueError, match="statuses"):
        status_figures([np.zeros(3)], [np.zeros(3)], [["ok"] * 2], [[""] * 3])


def test_the_loss_summary_reports_what_the_status_promises():
    """`_loss_summary` (every sequential evaluation, whatever the flags) carries the four figures."""
    from kinefuse.eval.sequential import SequenceResult
    from kinefuse.objects import get_tool
    from kinefuse.track.tracker import TrackResult

    pos = np.r_[np.zeros(5), np.full(12, 9.0), np.zeros(3)]
    axis = np.zeros(20)
    status = ["ok"] * 5 + ["uncertain"] * 3 + ["lost"] + ["uncertain"] * 8 + ["ok", "lost", "ok"]
    T = np.broadcast_to(np.eye(4), (20, 4, 4))
    z = np.zeros(20)
    seq = SequenceResult(T, T, pos, z, z, z, 5, axis_deg=axis, roll_deg=z)
    log = [TrackResult(np.eye(4), [], {}, st, None, 0.5) for st in status]
    m = ev._loss_summary([seq], [log], get_tool("pencil"), "truth")
    assert m["ok_precision"] == 1.0 and m["ok_updates"] == 7
    assert m["diverged_not_ok"] == 1.0 and m["diverged_frames"] == 12
    assert (m["loss_events"], m["loss_events_caught"], m["events_caught"]) == (1, 1, 1.0)
    assert m["loss_events_from_recovery"] == 0
    assert m["tolerance_updates"] == 8 and m["false_lost"] == 1 / 8


def _scripted_track(model, frames, tool, hand, **options):
    """A `_track` stand-in: the true pose, 10 cm off along x from frame 2 on; "ok" on the first 3 frames (one
    of them diverged), "lost" after."""
    from kinefuse.eval.sequential import track_sequence
    from kinefuse.track.tracker import TrackResult

    def step(frame, T_hyp):
        T = np.array(frame["T_cam_obj"])
        T[0, 3] += 0.1 * (frame["frame"] >= 2)
        return T

    res = track_sequence(step, frames, tool.model_points, tool.symmetry, tool.axis)
    return res, [TrackResult(T, [T], {}, "ok" if t < 3 else "lost") for t, T in enumerate(res.T_est)]


def test_evaluate_cli_shows_what_the_status_promises(tiny_data, monkeypatch, capsys):
    monkeypatch.setattr(ev, "_track", _scripted_track)
    argv = ["evaluate", "--run", "vonly-cpu", "--data", str(tiny_data), "--mode", "sequential",
            "--occlusion", "0,0.5", "--json"]  # fmt: skip
    assert main(argv) == 0
    cap = capsys.readouterr()
    res = json.loads(cap.out)["results"]
    for m in res.values():  # 8 frames: 0-1 within and "ok", 2 diverged and "ok", 3-7 diverged and "lost"
        assert m["ok_precision"] == pytest.approx(2 / 3) and m["ok_updates"] == 3
        assert m["diverged_not_ok"] == pytest.approx(5 / 6) and m["false_lost"] == 0.0
        assert m["loss_events"] == 0 and m["events_caught"] is None  # 6 diverged updates: no event
    lines = status_table(res)
    assert lines[0].startswith("status: ok within <= 2 cm and <= 20 deg of long axis")
    assert "ok prec" in lines[1] and "false lost" in lines[1]
    assert lines[2].split() == ["target", ">=", "97%", ">=", "90%", ">=", "80%", "<=", "2%"]
    assert lines[3].split() == ["0%", "38%", "67%", "83%", "n/a", "0/0", "0", "0%"]
    assert all(line in cap.err for line in lines)
