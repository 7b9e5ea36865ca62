"""A smoke-sized `kinefuse demo` and `kinefuse track`: every output file, the table, bad input."""

import json

import numpy as np
import pytest

from kinefuse.cli.main import main
from kinefuse.data.dataset import FrameDataset


@pytest.mark.slow
def test_smoke_demo_writes_every_output(tiny_run, tmp_path, capsys):
    out = tmp_path / "demo"
    rc = main(
        [
            "demo",
            "--out",
            str(out),
            "--frames",
            "6",
            "--size",
            "96x72",
            "--occlusion",
            "0.3",
            "--vonly",
            str(tiny_run),
            "--kinefuse",
            str(tiny_run),
        ]
    )
    assert rc == 0
    table = capsys.readouterr().out
    assert "pos err (cm)" in table and "vonly" in table and "kinefuse" in table
    assert "long axis (deg)" in table and "roll (deg)" in table and "geodesic (deg)" in table
    for name in ("tracking.mp4", "tracking.png", "errors.png", "tracking.rrd", "summary.json"):
        assert (out / name).stat().st_size > 500, name
    s = json.loads((out / "summary.json").read_text())
    assert (
        s["frames"] == 6 and set(s["models"]) == {"vonly", "kinefuse"} and s["models"]["kinefuse"]["hz"] > 0
    )
    # the long axis' angle and the roll are the two parts of the geodesic angle: neither exceeds it
    for m in s["models"].values():
        assert 0 <= m["axis_deg_mean"] <= m["ang_deg_mean"] + 1e-9
        assert 0 <= m["roll_deg_mean"] <= m["ang_deg_mean"] + 1e-9
    # the trackers know the simulated hand-eye transform: the hand's checks and recovery's priors are on
    assert all(m["hand_checks"] and m["iterations"] >= 1 for m in s["models"].values())
    # the status share: of the updates, those "ok", and of those the share within the task tolerance
    assert "ok share" in table and "ok within 2 cm, 20 deg axis" in table and table == s["table"] + "\n"
    for m in s["models"].values():
        assert m["ok_share"] == m["status_counts"].get("ok", 0) / 6
        assert m["ok_precision"] is None or 0.0 <= m["ok_precision"] <= 1.0


def test_demo_ok_share_and_precision_are_the_evaluations():
    """The demo's ok share and precision on synthetic tracks: the evaluation's ok_precision
    (`kinefuse.eval.sequential.status_figures`), None without an "ok" or without ground truth."""
    import numpy as np

    from kinefuse.eval.sequential import status_figures
    from kinefuse.tracktools.demo import ok_figures, ok_table

    pos = np.array([0.5, 2.0, 2.5, 0.1, 9.0, 0.3])
    axis = np.array([3.0, 20.0, 1.0, 25.0, 90.0, 0.0])
    status = ["ok", "ok", "ok", "ok", "uncertain", "lost"]
    r = {"pos_cm": pos, "axis_deg": axis, "status": status}
    m = ok_figures(r)
    assert m == {"ok_share": 4 / 6, "ok_precision": 0.5}
    assert m["ok_precision"] == status_figures([pos], [axis], [status], [[""] * 6])["ok_precision"]
    assert ok_figures({**r, "status": ["lost"] * 6}) == {"ok_share": 0.0, "ok_precision": None}
    blind = ok_figures({**r, "pos_cm": np.full(6, np.nan), "axis_deg": np.full(6, np.nan)})
    assert blind == {"ok_share": 4 / 6, "ok_precision": None}  # no ground truth (a recording)
    lines = ok_table({"vonly": m, "kinefuse": blind}).splitlines()
    assert lines[0].split()[:3] == ["model", "ok", "share"]
    assert lines[1].split() == ["vonly", "67%", "50%"] and lines[2].split() == ["kinefuse", "67%", "n/a"]


@pytest.mark.slow
def test_track_a_recorded_episode(tiny_data, tiny_run, tmp_path, capsys):
    ep = FrameDataset(tiny_data, split="test").episodes[0]["path"]
    assert (
        main(["track", "--episode", str(ep), "--checkpoint", str(tiny_run), "--out", str(tmp_path / "t")])
        == 0
    )
    assert (tmp_path / "t" / "tracking.rrd").is_file() and "pos err" in capsys.readouterr().out


def test_demo_bad_input(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--occlusion", "1.5"]) == 2
    assert "--occlusion" in capsys.readouterr().err
    assert (
        main(["demo", "--out", str(tmp_path), "--vonly", "no-such-model", "--frames", "2", "--size", "64x48"])
        == 2
    )
    assert "no-such-model" in capsys.readouterr().err


@pytest.mark.slow
def test_shipped_checkpoints_load_into_trackers():
    import numpy as np

    from kinefuse import pretrained
    from kinefuse.track import Tracker, available

    assert {"vonly-cpu", "kinefuse-cpu"} <= set(available())
    K = np.array([[615.0, 0, 319.5], [0, 615.0, 239.5], [0, 0, 1]])
    for name, haptic in (("vonly-cpu", False), ("kinefuse-cpu", True)):
        trk = Tracker.from_run(name, K=K)
        assert trk.model.uses_haptics is haptic and trk.model.cfg.crop_px == 64
        assert trk.image_hw is None  # taken from the first frame
        assert (pretrained(name) / "config.json").is_file()


@pytest.mark.slow
def test_demo_tool_of_one_tool_and_family_checkpoints(tiny_run, tmp_path, capsys):
    """The demo's tool: the one-tool checkpoints' own; --tool must match them; checkpoints trained on several
    tools take any tool, and need --tool when no one-tool checkpoint fixes it."""
    import shutil

    import pytest

    from kinefuse.errors import InputError
    from kinefuse.objects import spec_record
    from kinefuse.objects.record import record_signature
    from kinefuse.tracktools.demo import checkpoints_tool

    family = tmp_path / "family"
    shutil.copytree(tiny_run, family)
    config = json.loads((family / "config.json").read_text())
    config["tools"] = [spec_record("marker"), spec_record("pencil")]
    (family / "config.json").write_text(json.dumps(config))
    one, fam = str(tiny_run), str(family)
    assert record_signature(checkpoints_tool({"a": one, "b": one}))["name"] == "pencil"
    with pytest.raises(InputError, match="--tool marker: tool 'marker' is not the tool --a was trained on"):
        checkpoints_tool({"a": one, "b": fam}, "marker")  # the one-tool checkpoint was trained on the pencil
    assert record_signature(checkpoints_tool({"a": one, "b": fam}))["name"] == "pencil"
    with pytest.raises(InputError, match="every checkpoint was trained on several tools"):
        checkpoints_tool({"a": fam, "b": fam})
    assert record_signature(checkpoints_tool({"a": fam, "b": fam}, "screwdriver"))["name"] == "screwdriver"
    out = tmp_path / "demo"
    argv = ["demo", "--out", str(out), "--frames", "3", "--size", "64x48", "--vonly", fam, "--kinefuse", fam]
    assert main([*argv, "--tool", "marker"]) == 0
    assert json.loads((out / "summary.json").read_text())["frames"] == 3
    capsys.readouterr()


def test_the_still_shows_the_end_of_the_first_hidden_stretch():
    from kinefuse.tracktools.offline import still_index

    seen = [50] * 30 + [0] * 10 + [50] * 20 + [0] * 5
    frames = [{"mask": np.ones(k, dtype=np.uint8)} for k in seen]
    assert still_index(frames, len(frames)) == 39
    assert still_index([{"mask": None}] * 60, 60) == 35 and still_index(frames[:10], 10) == 9
