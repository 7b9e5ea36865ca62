"""A smoke-sized `kinefuse demo` and `kinefuse track`: every output file, the table, bad input."""

import json

from kinefuse.cli.main import main
from kinefuse.data.dataset import FrameDataset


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
    for name in ("tracking.mp4", "tracking.png", "errors.png", "tracking.rrd", "summary.json"):
        assert (out / name).stat().st_size > 500, name
    s = json.loads((out / "summary.json").read_text())
    assert (
        s["frames"] == 6 and set(s["models"]) == {"vonly", "kinefuse"} and s["models"]["kinefuse"]["hz"] > 0
    )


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
