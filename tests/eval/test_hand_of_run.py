"""Issue 15: the sequential evaluation tracks with the hand its dataset records, not ours, and `kinefuse
evaluate` refuses a haptic run trained on another hand than the dataset's (one line naming both)."""

from __future__ import annotations

import json

import pytest

from kinefuse.cli.main import main
from kinefuse.data.dataset import FrameDataset
from kinefuse.errors import InputError
from kinefuse.eval import evaluate as ev
from kinefuse.hand import load_hand
from kinefuse.models.checkpoint import load_run
from kinefuse.objects import get_tool
from kinefuse.track.pretrained import pretrained


def _spy(monkeypatch) -> list:
    """Replace the tracking of `sequential` by an oracle that records the hand it was given."""
    from kinefuse.eval.sequential import track_sequence
    from kinefuse.track.tracker import TrackResult

    hands = []

    def spy_track(model, frames, tool, hand, **options):
        hands.append(hand)
        oracle = lambda fr, T: fr["T_cam_obj"]  # noqa: E731
        res = track_sequence(oracle, frames, tool.model_points, tool.symmetry, tool.axis)
        return res, [TrackResult(T, [T], {}, "ok") for T in res.T_est]

    monkeypatch.setattr(ev, "_track", spy_track)
    return hands


@pytest.mark.slow
def test_sequential_takes_the_hand_its_dataset_records(tri_data, tiny_data, monkeypatch):
    hands = _spy(monkeypatch)
    tool = get_tool("pencil")
    ev.sequential(None, FrameDataset(tri_data, split="test").episodes, tool, ratios=(0.0,))
    ev.sequential(None, FrameDataset(tiny_data, split="test").episodes, tool, ratios=(0.0,))
    assert [(h.name, h.n_joints) for h in hands] == [("tri_hand", 9), ("kinefuse_hand", 16)]
    ours = load_hand()
    ev.sequential(None, FrameDataset(tiny_data, split="test").episodes, tool, ratios=(0.0,), hand=ours)
    assert hands[-1] is ours  # a hand given is used as it is


def test_track_episode_needs_a_hand(tri_data):
    frames = list(ev.episode_frames(FrameDataset(tri_data, split="test").episodes[0]["path"]))
    with pytest.raises(InputError, match="hand is required"):
        ev.track_episode(None, frames, get_tool("pencil"))


def test_run_hand_refuses_a_haptic_model_of_another_hand(tri_data, tiny_data):
    model, config = load_run(pretrained("kinefuse-cpu"))
    with pytest.raises(InputError) as exc:
        ev.run_hand(model, config, tri_data, "kinefuse-cpu")
    msg = str(exc.value)
    assert "\n" not in msg and str(tri_data) in msg and "kinefuse-cpu" in msg and "9 joints" in msg, msg
    assert ev.run_hand(model, config, tiny_data).name == "kinefuse_hand"
    vmodel, vconfig = load_run(pretrained("vonly-cpu"))  # vision only: the dataset's hand, for the priors
    assert ev.run_hand(vmodel, vconfig, tri_data).n_joints == 9


@pytest.mark.slow
def test_evaluate_cli_refuses_a_run_of_another_hand(tri_data, tiny_run, capsys):
    argv = ["evaluate", "--run", str(tiny_run), "--data", str(tri_data), "--mode", "sequential"]
    assert main([*argv, "--occlusion", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert str(tri_data) in err and str(tiny_run) in err and "tri_hand" in err, err


@pytest.mark.slow
def test_evaluate_cli_registers_with_the_datasets_fingertips(tri_data, capsys):
    """A vision-only checkpoint on another hand's episodes, registered from the first frame (the fingertip
    priors of the dataset's 9-joint hand; with our hand the Tracker refused the 9-joint haptic records)."""
    argv = ["evaluate", "--run", "vonly-cpu", "--data", str(tri_data), "--mode", "sequential", "--occlusion"]
    assert main([*argv, "0", "--init", "register", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["hand"] == "tri_hand" and out["results"]["0.0"]["registrations"] >= 1
