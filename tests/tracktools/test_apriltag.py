"""AprilTag ground truth: a plate drawn on a simulated tool is detected at its true pose; track reports it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kinefuse.cli.main import main
from kinefuse.data.io import read_episode
from kinefuse.errors import InputError
from kinefuse.geometry.metrics import angular_error_deg, position_error_cm
from kinefuse.objects import get_tool
from kinefuse.tracktools import apriltag as A

# 40 mm tag36h11 at ~0.37 m in 320x240 frames (about 30 px across): the tag's reference against the true pose
TAG_POS_TOL_MM = 3.0  # measured on this episode: mean 0.9 mm, max 1.4 mm (8/8 frames seen)
TAG_ANG_TOL_DEG = 2.0  # measured: mean 0.4 deg, max 0.5 deg


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    """One simulated 8-frame episode at 320x240 (large enough for the tag to be read)."""
    from kinefuse.data.generate import generate

    out = tmp_path_factory.mktemp("tag") / "ds"
    generate(out, episodes=1, frames=8, val_episodes=0, test_episodes=0, width=320, height=240, seed=11,
             progress=False)  # fmt: skip
    return out


@pytest.mark.slow
def test_tag_reference_is_within_tolerance_of_the_true_pose(episode):
    arrays, attrs = read_episode(episode / "train_00000.h5")
    tool = get_tool(attrs["object_name"])
    plate = A.plate_behind_tool(tool, arrays["T_cam_obj"][0])
    drawn = A.render_episode_plate(arrays, plate)
    assert (drawn["rgb"] != arrays["rgb"]).any(axis=-1).sum() > 8 * 200  # the plate covers pixels each frame
    frames = [{"rgb": drawn["rgb"][t], "K": arrays["K"]} for t in range(len(drawn["rgb"]))]
    refs, seen = A.tag_references(frames, plate)
    assert seen.sum() >= 6, seen
    G = arrays["T_cam_obj"][seen]
    pos_mm = 10 * position_error_cm(refs[seen], G)
    ang = angular_error_deg(refs[seen], G)  # the full rotation (the tag fixes the roll of a symmetric tool)
    assert pos_mm.max() < TAG_POS_TOL_MM and ang.max() < TAG_ANG_TOL_DEG, (pos_mm, ang)
    # no tag in the plain frames
    assert not A.tag_references([{"rgb": arrays["rgb"][0], "K": arrays["K"]}], plate)[1].any()


def test_plate_is_hidden_behind_nearer_surfaces():
    K = np.array([[300.0, 0, 159.5], [0, 300.0, 119.5], [0, 0, 1]])
    T = np.eye(4)
    T[2, 3] = 0.3
    plate = A.TagPlate("tag36h11", 3, 0.04, np.eye(4))
    T_face = T.copy()
    T_face[:3, :3] = np.diag([1.0, -1.0, -1.0])  # the printed face (tag z) towards the camera
    rgb, depth = np.zeros((240, 320, 3), np.uint8), np.zeros((240, 320), np.float32)
    r, d = A.render_tag_plate(rgb, depth, K, T_face, plate)
    assert (d > 0).sum() > 1000 and np.isclose(d[120, 160], 0.3, atol=1e-6)
    det = A.TagDetector(plate, K)
    np.testing.assert_allclose(det.reference(r), T_face, atol=2e-3)
    wall = np.full((240, 320), 0.2, np.float32)  # something nearer than the plate everywhere
    r2, d2 = A.render_tag_plate(rgb, wall, K, T_face, plate)
    assert not r2.any() and np.array_equal(d2, wall)
    r3, _ = A.render_tag_plate(rgb, depth, K, T, plate)  # seen from behind: a grey plate, no tag
    assert r3.any() and det.reference(r3) is None


@pytest.mark.slow
def test_export_with_tag_plate_and_track_prints_the_tag_table(episode, tiny_run, tmp_path, capsys):
    rec = tmp_path / "tag.mcap"
    argv = ["data", "export", str(episode), "--episode", "0", "--out", str(rec), "--tag-plate", "auto"]
    assert main(argv) == 0
    plate_file = tmp_path / "tag.tag.json"
    assert A.load_plate(plate_file).size_m == 0.04
    out = tmp_path / "t"
    argv = ["track", "--episode", str(rec), "--checkpoint", str(tiny_run), "--out", str(out)]
    assert main([*argv, "--tag", str(plate_file)]) == 0
    table = capsys.readouterr().out
    assert "AprilTag reference (tag36h11 id 0, 40 mm)" in table and "tag vs truth" in table
    s = json.loads((out / "summary.json").read_text())["apriltag"]
    assert s["frames_seen"] >= 6 and s["tag_vs_truth"]["pos_cm_mean"] < TAG_POS_TOL_MM / 10
    assert next(iter(s["models"].values()))["pos_cm_mean"] is not None


def test_bad_plate_files(tmp_path, capsys):
    p = tmp_path / "plate.json"
    good = {"family": "tag36h11", "id": 0, "size_m": 0.04, "T_obj_tag": np.eye(4).tolist()}
    for change, match in (
        ({"family": "tag99"}, "family 'tag99' not supported"),
        ({"size_m": 40}, "size_m must be"),
        ({"id": -1}, "id must be"),
        ({"T_obj_tag": [[1, 0], [0, 1]]}, "T_obj_tag"),
    ):
        p.write_text(json.dumps({**good, **change}))
        with pytest.raises(InputError, match=match):
            A.load_plate(p)
    p.write_text("{nope")
    with pytest.raises(InputError, match="not valid JSON"):
        A.load_plate(p)
    argv = ["track", "--episode", str(tmp_path / "x.mcap"), "--checkpoint", "kinefuse-cpu"]
    assert main([*argv, "--out", str(tmp_path / "o"), "--tag", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert "not valid JSON" in err and len(err.splitlines()) == 1
