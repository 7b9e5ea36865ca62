"""`kinefuse data stats|show|check|index` on a small dataset of synthetic episodes."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from kinefuse import schema as S
from kinefuse.cli.main import main
from kinefuse.data import io
from kinefuse.data.show import axes_pixels, resolve_episode, show_episode
from kinefuse.data.stats import dataset_stats, rotation_range_deg, translation_range_cm


def test_ranges_on_hand_made_poses():
    T = np.tile(np.eye(4), (3, 1, 1))
    a = np.radians(30.0)
    T[1, :3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
    T[2, :3, 3] = [0.03, 0.04, 0.0]
    assert rotation_range_deg(T) == pytest.approx(30.0)
    assert translation_range_cm(T) == pytest.approx(5.0)


def test_stats_figures(fake_dataset):
    s = dataset_stats(fake_dataset)
    a = s["all"]
    assert (a["episodes"], a["frames"], a["clean_episodes"], a["occluded_episodes"]) == (5, 35, 3, 2)
    assert (s["train"]["frames"], s["val"]["frames"], s["test"]["frames"]) == (18, 8, 9)
    assert sum(a["visible_fraction_hist"]["counts"]) == 35
    # recompute two figures directly from the files
    rot, contact = [], []
    for p in sorted(fake_dataset.glob("*.h5")):
        arrays, _ = io.read_episode(p)
        rot.append(rotation_range_deg(arrays[S.T_CAM_OBJ]))
        contact.append(arrays[S.CONTACT][:, 0:4].any(axis=1))
    assert a["rotation_range_deg"]["max"] == pytest.approx(max(rot))
    assert a["contact_rate"]["f0"] == pytest.approx(np.concatenate(contact).mean())
    assert 0 < a["max_penetration_mm"] <= 1.0
    assert a["force_norm_N"]["max"] > 0 and a["dropped_episodes"] == 0


def test_stats_grasp_figures(fake_dataset):
    """The share of frames with 0, 1, >= 2 fingers in contact, recomputed from the files; the fake episodes
    carry no simulator attributes, so the tool's support is reported as unknown, not invented."""
    a = dataset_stats(fake_dataset)["all"]
    n = []
    for p in sorted(fake_dataset.glob("*.h5")):
        arrays, _ = io.read_episode(p)
        n.append(arrays[S.CONTACT].reshape(len(arrays[S.CONTACT]), 4, 4).any(axis=2).sum(axis=1))
    n = np.concatenate(n)
    tips = a["fingertips_in_contact_share"]
    assert tips["0"] == pytest.approx(np.mean(n == 0)) and tips["2+"] == pytest.approx(np.mean(n >= 2))
    assert sum(tips.values()) == pytest.approx(1.0) and a["dropped_share"] == 0.0
    sup = a["tool_support"]
    assert sup["motions"] == {"unknown": 5} and sup["weight_compensated"]["mean"] is None
    assert sup["guide_force_max_N"] is None


def test_cli_stats_json(fake_dataset, capsys):
    assert main(["data", "stats", str(fake_dataset), "--json"]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert out["all"]["frames"] == 35
    assert "rotation from frame 0" in cap.err


@pytest.mark.slow
def test_show_png_and_mp4(fake_dataset, tmp_path):
    png = tmp_path / "sheet.png"
    assert main(["data", "show", str(fake_dataset), "--episode", "2", "--out", str(png)]) == 0
    img = cv2.imread(str(png))
    assert img is not None and img.shape[0] > 500 and img.shape[1] > 500
    mp4 = tmp_path / "ep.mp4"
    show_episode(fake_dataset, "test_00000", mp4)
    cap = cv2.VideoCapture(str(mp4))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 9
    ok, frame = cap.read()
    assert ok and frame.shape == (12, 16, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "ep.mp4", "sheet.png"]  # no temp files left


def test_axes_projection():
    K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    T = np.eye(4)
    T[:3, 3] = [0, 0, 0.5]
    uv = axes_pixels(K, T, length_m=0.05)
    np.testing.assert_allclose(uv, [[50, 40], [60, 40], [50, 50], [50, 40]], atol=1e-9)  # z: optical axis
    T[2, 3] = -0.5
    assert axes_pixels(K, T) is None


def test_resolve_episode(fake_dataset):
    assert resolve_episode(fake_dataset, 0).name == "train_00000.h5"
    assert resolve_episode(fake_dataset, "val_00000").name == "val_00000.h5"
    assert resolve_episode(fake_dataset / "val_00000.h5", None).name == "val_00000.h5"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["data", "show", "{ds}", "--episode", "9", "--out", "{tmp}/x.png"], "out of range"),
        (["data", "show", "{ds}", "--episode", "nope", "--out", "{tmp}/x.png"], "no episode 'nope'"),
        (["data", "show", "{ds}", "--episode", "0", "--out", "{tmp}/x.gif"], "must end with .png"),
        (["data", "show", "{ds}", "--episode", "0", "--out", "{tmp}/no/x.png"], "does not exist"),
        (["data", "stats", "{tmp}/missing"], "no manifest"),
    ],
)
def test_data_bad_input_exit_2(fake_dataset, tmp_path, capsys, argv, message):
    argv = [a.format(ds=fake_dataset, tmp=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_check_and_index(fake_dataset, capsys):
    assert main(["data", "check", str(fake_dataset), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["counts"]["episodes"] == 5
    (fake_dataset / io.MANIFEST_NAME).unlink()
    assert main(["data", "index", str(fake_dataset)]) == 0
    assert io.check_manifest(fake_dataset)["counts"]["frames"] == 35
    p = fake_dataset / "train_00002.h5"
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0x01
    p.write_bytes(bytes(data))
    assert main(["data", "check", str(fake_dataset)]) == 2
    assert "train_00002.h5" in capsys.readouterr().err


def test_stats_hidden_windows(fake_episode, tmp_path, capsys):
    """The hidden windows (>= 30 frames below a quarter visible) counted from each episode's visible
    fraction, whatever made them, and the windows the moving occluder of occluders="windows" was scheduled
    for, from its description."""
    root = tmp_path / "ds"
    root.mkdir()
    vis = [np.ones(80), np.ones(80), np.ones(60)]
    vis[0][20:60] = 0.0  # 40 frames
    vis[1][10:30] = 0.1  # 20 frames: too short for a window
    vis[1][40:71] = 0.2  # 31 frames
    vis[2][5:40] = 0.0  # 35 frames, in an episode without the moving occluder
    for i, v in enumerate(vis):
        arrays, attrs = fake_episode(seed=i, T=len(v))
        arrays[S.VISIBLE_FRACTION] = v.astype(np.float32)
        if i < 2:
            windows = [{"enter": 10, "cover": 19, "uncover": 59, "exit": 68}] * (i + 1)
            attrs[S.ATTR_OCCLUDERS] = json.dumps([{"kind": "box", "moving": "windows", "windows": windows}])
        attrs.update({S.ATTR_SPLIT: "test", S.ATTR_EPISODE_INDEX: i, S.ATTR_EPISODE_ID: f"test_{i:05d}"})
        io.write_episode(root / f"test_{i:05d}.h5", arrays, attrs)
    io.write_manifest(root, generate_args={"test": True})
    hw = dataset_stats(root)["test"]["hidden_windows"]
    assert (hw["windows"], hw["episodes_with_windows"], hw["hidden_frames"]) == (3, 3, 106)
    assert hw["mean_frames"] == pytest.approx(106 / 3) and (hw["min_frames_seen"], hw["max_frames_seen"]) == (
        31,
        40,
    )
    assert hw["hidden_share"] == pytest.approx(106 / 220) and hw["longest_hidden_run_frames"] == 40
    assert (hw["moving_occluder_episodes"], hw["scheduled_windows"]) == (2, 3)
    assert main(["data", "stats", str(root)]) == 0
    assert "hidden windows (>= 30 frames with visible fraction < 0.25): 3 in 3 of 3 episodes" in (
        capsys.readouterr().err
    )
