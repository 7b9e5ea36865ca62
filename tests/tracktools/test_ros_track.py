"""`kinefuse track` on ROS 2 recordings: same poses as the HDF5 original, proxy metrics, bad recordings."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kinefuse.cli.main import main
from kinefuse.data import ros
from kinefuse.data.dataset import FrameDataset
from kinefuse.data.io import read_episode
from kinefuse.track.tracker import Tracker
from kinefuse.tracktools.demo import frames_of
from kinefuse.tracktools.offline import track_frames
from kinefuse.tracktools.proxy import jitter_mm, proxy_metrics

POSE_TOL_M = 1e-6  # HDF5 vs MCAP: identical images and haptics, stamps rounded to ns; poses agree to this


def _poses(xyz_mm):
    T = np.tile(np.eye(4), (len(xyz_mm), 1, 1))
    T[:, :3, 3] = np.asarray(xyz_mm, dtype=np.float64) / 1000.0
    return T


def test_proxy_metrics():
    smooth = _poses([[t * 2.0, 0, 300] for t in range(10)])  # 2 mm per frame, constant
    assert jitter_mm(smooth) == pytest.approx(0.0, abs=1e-9)
    shaky = _poses([[(-1) ** t, 0, 300] for t in range(11)])  # steps of +-2 mm along x
    assert jitter_mm(shaky) == pytest.approx(2.0)
    jump = _poses([[0, 0, 300]] * 5 + [[15, 0, 300]] * 5)
    m = proxy_metrics(jump, ["ok"] * 9 + ["kept"])
    assert m["failures"] == 1 and m["failure_frames"] == [5] and m["max_jump_mm"] == pytest.approx(15.0)
    assert m["status_counts"] == {"ok": 9, "kept": 1} and m["failure_jump_mm"] == 10.0
    assert proxy_metrics(jump, jump_mm=20.0)["failures"] == 0


@pytest.fixture(scope="module")
def episode_and_recording(tiny_data, tmp_path_factory):
    ep = FrameDataset(tiny_data, split="test").episodes[0]["path"]
    out = tmp_path_factory.mktemp("ros") / "test.mcap"
    assert main(["data", "export", str(tiny_data), "--episode", "test_00000", "--out", str(out)]) == 0
    return ep, out


@pytest.mark.slow
def test_mcap_tracks_with_the_same_poses_as_hdf5(episode_and_recording, tiny_run):
    ep, rec = episode_and_recording
    h5_frames = frames_of(read_episode(ep)[0])
    arrays, _ = ros.read_recording(rec)
    ros_frames = ros.frames_of_recording(arrays)
    K, hw = h5_frames[0]["K"], h5_frames[0]["rgb"].shape[:2]
    a = track_frames({"m": Tracker.from_run(tiny_run, K=K, image_hw=hw)}, h5_frames)["m"]
    b = track_frames({"m": Tracker.from_run(tiny_run, K=K, image_hw=hw)}, ros_frames, T_init=arrays["T_init"])
    b = b["m"]
    np.testing.assert_allclose(b["T"], a["T"], atol=POSE_TOL_M)
    np.testing.assert_allclose(b["pos_cm"], a["pos_cm"], atol=POSE_TOL_M * 100)


@pytest.mark.slow
def test_track_cli_on_mcap_bag_and_hdf5_writes_proxy_metrics(
    episode_and_recording, tiny_run, tmp_path, capsys
):
    ep, rec = episode_and_recording
    bag = tmp_path / "bag"
    assert main(["data", "export", str(ep), "--format", "rosbag2", "--out", str(bag)]) == 0
    for name, src in (("mcap", rec), ("bag", bag), ("h5", ep)):
        out = tmp_path / name
        assert main(["track", "--episode", str(src), "--checkpoint", str(tiny_run), "--out", str(out)]) == 0
        assert "jitter (mm)" in capsys.readouterr().out
        s = json.loads((out / "summary.json").read_text())
        m = next(iter(s["models"].values()))
        assert m["jitter_mm"] >= 0 and m["failures"] >= 0 and m["failure_jump_mm"] == 10.0
        assert sum(m["status_counts"].values()) == s["frames"] and m["pos_cm_mean"] is not None
        assert (out / "tracking.rrd").is_file() and (out / "tracking.mp4").is_file()
        assert s["ground_truth"] and ("recording" in s) == (name != "h5")


@pytest.mark.slow
def test_track_without_ground_truth(episode_and_recording, tiny_run, tmp_path, capsys):
    _, rec = episode_and_recording
    topics = tmp_path / "topics.yaml"
    topics.write_text("ground_truth: null\ninitial_pose: /tool/pose_gt\n")
    out = tmp_path / "t"
    argv = ["track", "--episode", str(rec), "--topics", str(topics), "--checkpoint", str(tiny_run)]
    assert main([*argv, "--out", str(out), "--jump-mm", "5"]) == 0
    assert "n/a" in capsys.readouterr().out
    s = json.loads((out / "summary.json").read_text())
    m = next(iter(s["models"].values()))
    assert not s["ground_truth"] and m["pos_cm_mean"] is None and m["failure_jump_mm"] == 5.0
    assert m["jitter_mm"] >= 0 and (out / "errors.png").stat().st_size > 500


def test_track_bad_recording_exits_2_with_one_line(episode_and_recording, tiny_run, tmp_path, capsys):
    ep, rec = episode_and_recording
    topics = tmp_path / "topics.json"
    topics.write_text(json.dumps({"contact": "/no/such/topic"}))
    base = ["track", "--checkpoint", str(tiny_run), "--out", str(tmp_path / "o")]
    for argv, match in (
        (["--episode", str(rec), "--topics", str(topics)], "topic /no/such/topic"),
        (["--episode", str(ep), "--topics", str(topics)], "--topics: only for ROS 2 recordings"),
        (["--episode", str(tmp_path / "none.mcap")], "does not exist"),
    ):
        assert main([*base, *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert match in err and len(err.splitlines()) == 1, err


def test_track_tool_of_a_recording(episode_and_recording, tiny_run, tmp_path, capsys):
    """A recording carries no tool: --tool names it; another tool than a one-tool run's needs --new-tool, a
    run trained on several tools needs --tool, and an HDF5 episode (which records its tool) refuses it."""
    import shutil

    from kinefuse.errors import InputError
    from kinefuse.objects import spec_record
    from kinefuse.tracktools.demo import recording_tool

    ep, rec = episode_and_recording
    base = ["track", "--checkpoint", str(tiny_run)]
    assert main([*base, "--out", str(tmp_path / "a"), "--episode", str(rec), "--tool", "marker"]) == 2
    err = capsys.readouterr().err.strip()
    assert "tool 'marker' is not the tool the model was trained on" in err and "--new-tool" in err
    assert main([*base, "--out", str(tmp_path / "b"), "--episode", str(ep), "--tool", "pencil"]) == 2
    assert "records its own tool" in capsys.readouterr().err
    assert recording_tool(tiny_run, None, False) is None  # the run's own
    assert recording_tool(tiny_run, "marker", True).name == "marker"
    family = tmp_path / "family"
    shutil.copytree(tiny_run, family)
    config = json.loads((family / "config.json").read_text())
    config["tools"] = [spec_record("marker"), spec_record("pencil")]
    (family / "config.json").write_text(json.dumps(config))
    with pytest.raises(InputError, match=r"trained on several tools \(marker, pencil\)"):
        recording_tool(family, None, False)
    assert recording_tool(family, "screwdriver", False).name == "screwdriver"  # any tool, seen or not
