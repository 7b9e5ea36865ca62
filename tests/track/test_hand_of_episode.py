"""Issue 15: the offline tools take the hand from where it is recorded, not our hand: an episode's hand
(`kinefuse.data.io.episode_hand`), the calibration's hand bound, `kinefuse track`'s tracker and Rerun
recording, the demo's simulated hand (`checkpoints_hand`) and `kinefuse data export`."""

from __future__ import annotations

import json
import shutil

import h5py
import pytest

from kinefuse import schema as S
from kinefuse.data import io
from kinefuse.data.dataset import FrameDataset
from kinefuse.data.io import episode_hand, episodes_hand
from kinefuse.errors import InputError
from kinefuse.hand import load_hand
from kinefuse.hand.constants import TRI_HAND_URDF
from kinefuse.track.confidence import load_calibration
from kinefuse.track.pretrained import pretrained
from kinefuse.tracktools import demo
from kinefuse.tracktools.calibrate import hand_bound


def _test_episode(data) -> str:
    return str(FrameDataset(data, split="test").episodes[0]["path"])


def test_episode_hand_from_the_manifest_or_the_sim_config(tri_data, tmp_path):
    assert episode_hand(_test_episode(tri_data)).n_joints == 9
    lone = tmp_path / "lone.h5"  # no manifest beside it: the hand its sim config names
    shutil.copy(_test_episode(tri_data), lone)
    assert episode_hand(lone).name == "tri_hand"
    with h5py.File(lone, "r+") as f:
        f.attrs[S.ATTR_HAND_URDF_SHA256] = "0" * 64  # simulated with another URDF than the one named
    io.reseal_attributes(lone)  # a deliberate edit: the file's own attribute checksum accepts it
    with pytest.raises(InputError) as exc:
        episode_hand(lone)
    msg = str(exc.value)
    assert "\n" not in msg and str(lone) in msg and "sha256 000000000000" in msg, msg


def test_episodes_of_two_hands_are_refused(tri_data, tiny_data):
    eps = FrameDataset(tri_data, split="test").episodes + FrameDataset(tiny_data, split="test").episodes
    with pytest.raises(InputError, match="different hands.*9 joints|different hands.*16 joints"):
        episodes_hand(eps)


def test_hand_bound_takes_the_episodes_hand(tri_data):
    eps = FrameDataset(tri_data, split="val").episodes
    tri = load_hand(TRI_HAND_URDF)
    assert hand_bound(eps) == hand_bound(eps, tri)
    with pytest.raises(InputError):  # our hand (16 joints) cannot read these 9-joint episodes
        hand_bound(eps, load_hand())


@pytest.mark.slow
def test_track_uses_the_episodes_hand_and_a_haptic_run_refuses_it(tri_data, tmp_path, monkeypatch):
    seen = []
    real = demo.write_rerun

    def spy(results, frames, hand, T_cam_palm, path):
        seen.append(hand)
        return real(results, frames, hand, T_cam_palm, path)

    monkeypatch.setattr(demo, "write_rerun", spy)
    ep = _test_episode(tri_data)
    s = demo.run_track(ep, "vonly-cpu", tmp_path / "v", log=lambda *a: None)  # vision only: any hand
    assert s["frames"] == 4 and [h.name for h in seen] == ["tri_hand"]
    with pytest.raises(InputError) as exc:  # KineFuse reads haptics: trained on our 16-joint hand
        demo.run_track(ep, "kinefuse-cpu", tmp_path / "k", log=lambda *a: None)
    assert "\n" not in str(exc.value) and "9 joints, trained on 16" in str(exc.value), exc.value


def _fake_run(tmp_path, name: str, hand_record) -> str:
    """A run folder with only a config.json, its "hand" `hand_record` (all `checkpoints_hand` reads)."""
    run = tmp_path / name
    run.mkdir()
    config = json.loads((pretrained("kinefuse-cpu") / "config.json").read_text())
    config["hand"] = hand_record
    (run / "config.json").write_text(json.dumps(config))
    return str(run)


def test_the_demo_simulates_the_checkpoints_hand(tri_data, tmp_path):
    ours = {k: str(pretrained(v)) for k, v in demo.DEMO_CHECKPOINTS.items()}
    assert demo.checkpoints_hand(ours) == {}  # shipped checkpoints: our hand, the simulator's default
    record = json.loads((tri_data / "manifest.json").read_text())["hand"]
    tri = _fake_run(tmp_path, "tri", record)
    kw = demo.checkpoints_hand({"kinefuse": tri})
    assert kw["hand_urdf"] == str(TRI_HAND_URDF.resolve()) and kw["hand_palm"] is None
    with pytest.raises(InputError, match=r"--vonly .*: hand 'kinefuse_hand' is not .*the demo simulates one"):
        demo.checkpoints_hand({"kinefuse": tri, "vonly": ours["vonly"]})


def test_export_writes_the_episodes_joints(tri_data, tmp_path):
    from kinefuse.data.ros import export_episode, read_recording

    out = export_episode(tri_data, "test_00000", tmp_path / "tri.mcap")
    arrays, _ = read_recording(out, hand=load_hand(TRI_HAND_URDF))
    assert arrays[S.JOINT_POS].shape[1] == 9


@pytest.mark.slow
def test_calibration_takes_the_validation_episodes_hand(tri_data, tmp_path):
    from kinefuse.tracktools.calibrate import calibrate

    vonly = tmp_path / "vonly"
    shutil.copytree(pretrained("vonly-cpu"), vonly)  # calibrate writes tracking.json into the run
    cal = calibrate(
        vonly,
        tri_data,
        episodes=1,
        every=2,
        max_frames=4,
        log=lambda *a: None,
        iterations=1,
        diverged_data=tri_data,
        diverged_episodes=1,
        diverged_frames=3,
    )
    eps = FrameDataset(tri_data, split="val").episodes
    assert cal.iterations == 1 and load_calibration(vonly).iterations == 1  # the tracker's default now
    from kinefuse.track.config import TrackerConfig

    assert load_calibration(vonly).tracker == TrackerConfig(iterations=1)  # the options it was fitted for
    assert cal.hand_max_cm == pytest.approx(hand_bound(eps, load_hand(TRI_HAND_URDF))[0])
    # the tracker's own updates on the three-finger hand: 3 frames at each occlusion, none diverged here
    d = cal.info["diverged_model"]
    assert d["updates"] == 3 * 2 and cal.diverged is None and "no divergence model" in d["skipped"]
    kinefuse = tmp_path / "kinefuse"
    shutil.copytree(pretrained("kinefuse-cpu"), kinefuse)
    with pytest.raises(InputError, match="9 joints, trained on 16"):
        calibrate(kinefuse, tri_data, episodes=1, every=2, max_frames=4, log=lambda *a: None)


@pytest.mark.slow
def test_calibration_refuses_data_of_another_tool(tmp_path):
    """Thresholds fitted on a tool the model was not trained on would be wrong for its own: refused."""
    from kinefuse.data.generate import generate
    from kinefuse.tracktools.calibrate import calibrate

    data = tmp_path / "marker"
    generate(
        data,
        episodes=1,
        frames=2,
        val_episodes=1,
        width=64,
        height=48,
        seed=4,
        objects=("marker",),
        progress=False,
    )
    run = tmp_path / "vonly"
    shutil.copytree(pretrained("vonly-cpu"), run)
    with pytest.raises(InputError, match="tool 'marker' is not the tool the model was trained on"):
        calibrate(run, data, episodes=1, every=2, max_frames=2, log=lambda *a: None)
    shipped = (pretrained("vonly-cpu") / "tracking.json").read_text()
    assert (run / "tracking.json").read_text() == shipped  # nothing was overwritten


def test_calibrate_command_names_a_bad_dataset_in_one_line(capsys, tmp_path, tiny_data):
    """Either dataset missing: one line naming it, exit code 2, before any work; tracking.json untouched."""
    from kinefuse.cli.main import main

    run = tmp_path / "vonly"
    shutil.copytree(pretrained("vonly-cpu"), run)
    none = str(tmp_path / "none")
    for argv in (["--data", none], ["--data", str(tiny_data), "--diverged-data", none]):
        rc = main(["calibrate", str(run), *argv])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1 and "none" in err, err
        assert err.startswith("kinefuse calibrate: error: "), err
    assert (run / "tracking.json").read_bytes() == (pretrained("vonly-cpu") / "tracking.json").read_bytes()


def test_measure_command_names_a_bad_dataset_in_one_line(capsys, tmp_path):
    from kinefuse.cli.main import main

    rc = main(["measure", "vonly-cpu", "--data", str(tmp_path / "none"), "--json", str(tmp_path / "m.json")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "none" in err, err
    assert err.startswith("kinefuse measure: error: "), err
    assert not (tmp_path / "m.json").exists()
