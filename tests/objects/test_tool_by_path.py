"""Issue 15, item 1: a tool named by its mesh file everywhere a tool is named. A capsule written by trimesh
goes `generate --objects FILE.stl` -> `train` -> `evaluate` -> `track` by the CLI alone (the done-when), the
tool recorded in the manifest and config.json, and a run of one tool refuses data of another unless told."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from kinefuse.cli.main import main
from kinefuse.errors import InputError
from kinefuse.objects import get_tool, resolve_tool, spec_record, tool_difference, tool_from_record

SIZE = ["--width", "64", "--height", "48"]


def write_capsule(path: Path, unit: float = 0.001) -> Path:
    """A capsule 136 mm long and 16 mm across (radius 8 mm), in `unit`s (default millimetres)."""
    mesh = trimesh.creation.capsule(height=0.12 / unit, radius=0.008 / unit, count=[16, 16])
    mesh.export(path)
    return path


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


@pytest.fixture(scope="module")
def capsule_data(tmp_path_factory):
    """2 episodes (train, val) of 4 frames, 64x48, of a capsule in millimetres."""
    root = tmp_path_factory.mktemp("capsule")
    stl = write_capsule(root / "capsule.stl")
    data = root / "data"
    argv = ["generate", "--objects", str(stl), "--tool-scale", "0.001", "--tool-symmetry", "axis"]
    argv += ["--out", str(data), "--episodes", "1", "--val-episodes", "1", "--frames", "4", *SIZE]
    assert main(argv) == 0
    return stl, data


@pytest.fixture(scope="module")
def capsule_run(capsule_data):
    stl, data = capsule_data
    run = data.parent / "run"
    argv = ["train", "--encoder", "kinefuse", "--preset", "smoke", "--data", str(data), "--out", str(run)]
    argv += ["--steps", "2", "--batch-size", "2", "--workers", "0", "--no-bf16", "--val-frames", "1"]
    assert main(argv) == 0
    return run


@pytest.mark.slow
def test_capsule_generate_train_evaluate_track_by_the_cli(capsule_data, capsule_run, tmp_path, capsys):
    stl, data = capsule_data
    manifest = json.loads((data / "manifest.json").read_text())
    rec = manifest["tools"]["capsule"]
    assert rec["signature"]["mesh_sha256"] == spec_record(str(stl), 0.001, "axis")["signature"]["mesh_sha256"]
    assert rec["signature"]["symmetry"] == "axis" and rec["signature"]["scale"] == 0.001
    assert rec["source"]["mesh"] == str(stl.resolve())
    assert {e["object"] for e in manifest["episodes"]} == {"capsule"}
    config = json.loads((capsule_run / "config.json").read_text())
    assert config["tool"] == "capsule" and config["tool_record"] == rec
    # evaluate and track take the tool from the run: no path repeated
    capsys.readouterr()
    argv = ["evaluate", "--run", str(capsule_run), "--data", str(data), "--split", "val", "--json"]
    assert main([*argv, "--mode", "perframe", "--frames", "2", "--occlusion", "0"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["tool"] == "capsule" and np.isfinite(out["results"]["0.0"]["pos_cm"])
    assert main([*argv, "--mode", "sequential", "--occlusion", "0"]) == 0
    assert json.loads(capsys.readouterr().out)["tool"] == "capsule"
    ep = data / "val_00000.h5"
    assert (
        main(["track", "--episode", str(ep), "--checkpoint", str(capsule_run), "--out", str(tmp_path / "t")])
        == 0
    )
    summary = json.loads((tmp_path / "t" / "summary.json").read_text())
    assert summary["frames"] == 4 and summary["ground_truth"]


@pytest.mark.slow
def test_a_run_refuses_data_and_episodes_of_another_tool(capsule_run, tiny_data, capsys):
    """tiny_data is the pencil: evaluate and track name the difference in one line, or go on when told."""
    argv = ["evaluate", "--run", str(capsule_run), "--data", str(tiny_data), "--mode", "perframe"]
    argv += ["--frames", "1", "--occlusion", "0"]
    capsys.readouterr()
    assert main(argv) == 2
    err = _one_line_error(capsys)
    assert f"--data {tiny_data}: tool 'pencil' is not the tool the model was trained on ('capsule')" in err
    assert "--new-tool" in err
    assert main([*argv, "--new-tool"]) == 0
    assert "new tool (--new-tool): tool 'pencil'" in capsys.readouterr().err
    ep = sorted(tiny_data.glob("test_*.h5"))[0]
    track = [
        "track",
        "--episode",
        str(ep),
        "--checkpoint",
        str(capsule_run),
        "--out",
        str(tiny_data.parent / "t"),
    ]
    assert main(track) == 2
    assert "tool 'pencil' is not the tool the model was trained on ('capsule')" in _one_line_error(capsys)


@pytest.mark.slow
def test_the_tracker_takes_the_run_tool_and_refuses_a_changed_mesh(capsule_data, capsule_run):
    from kinefuse.track import Tracker

    stl, _ = capsule_data
    K = np.array([[60.0, 0, 32], [0, 60.0, 24], [0, 0, 1]])
    trk = Tracker.from_run(capsule_run, K=K)
    assert trk.tool.name == "capsule" and trk.tool.symmetry == "axis"
    assert np.isclose(trk.tool.length, 0.136, atol=1e-6)
    # a record whose digest is not the file's (the mesh rewritten since): refused
    config = json.loads((capsule_run / "config.json").read_text())
    config["tool_record"]["signature"]["mesh_sha256"] = "0" * 64
    with pytest.raises(InputError, match=r"the mesh of tool 'capsule', .*capsule.stl, changed since"):
        tool_from_record(config["tool_record"], "config.json")


@pytest.mark.parametrize(
    ("unit", "scale", "hint"),
    [(0.001, 1.0, "in millimetres? try --tool-scale 0.001"), (1.0, 0.001, "in metres? try --tool-scale 1")],
)
def test_units_check(tmp_path, capsys, unit, scale, hint):
    stl = write_capsule(tmp_path / "cap.stl", unit)
    argv = ["generate", "--objects", str(stl), "--tool-scale", str(scale), "--out", str(tmp_path / "d")]
    assert main([*argv, "--episodes", "1", "--frames", "2", *SIZE]) == 2
    err = _one_line_error(capsys)
    assert f"mesh {stl}: " in err and "a hand-held tool is 1-60 cm" in err and hint in err
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize(
    ("objects", "message"),
    [
        ("spoon", "--objects 'spoon': not a built-in tool (pencil, screwdriver, marker) nor a mesh file"),
        ("missing.stl", "--objects missing.stl: no such mesh file"),
        ("notes.txt", "nor a mesh file (.obj, .stl, .ply, .glb, .gltf)"),
    ],
)
def test_bad_objects(tmp_path, capsys, objects, message):
    argv = [
        "generate",
        "--objects",
        objects,
        "--out",
        str(tmp_path / "d"),
        "--episodes",
        "1",
        "--frames",
        "2",
    ]
    assert main(argv) == 2
    assert message in _one_line_error(capsys)


def test_tool_options_need_a_mesh(tmp_path, capsys):
    argv = ["generate", "--objects", "pencil", "--tool-scale", "0.001", "--out", str(tmp_path / "d")]
    assert main([*argv, "--episodes", "1", "--frames", "2"]) == 2
    assert "--tool-scale / --tool-symmetry: apply to mesh files in --objects" in _one_line_error(capsys)


def test_two_meshes_with_one_name_are_refused(tmp_path, capsys):
    a = write_capsule(tmp_path / "capsule.stl")
    (tmp_path / "b").mkdir()
    b = write_capsule(tmp_path / "b" / "capsule.stl")
    argv = ["generate", "--objects", f"{a},{b}", "--tool-scale", "0.001", "--out", str(tmp_path / "d")]
    assert main([*argv, "--episodes", "1", "--frames", "2"]) == 2
    assert "its tool name 'capsule' is also that of" in _one_line_error(capsys)


def test_records_and_differences(tmp_path):
    stl = write_capsule(tmp_path / "capsule.stl")
    rec = spec_record(str(stl), 0.001, "axis")
    assert tool_difference(rec, rec) is None
    assert tool_difference("pencil", spec_record("pencil")) is None  # a bare name: an older config.json
    assert "a mesh file, not a built-in tool" in tool_difference("pencil", rec)
    assert "symmetry none, not axis" in tool_difference(rec, spec_record(str(stl), 0.001, None))
    assert "scale 0.002, not 0.001" in tool_difference(rec, spec_record(str(stl), 0.002, "axis"))
    (tmp_path / "o").mkdir()
    other = write_capsule(tmp_path / "o" / "capsule.stl", 0.01)  # the same capsule in centimetres
    assert "mesh sha256" in tool_difference(rec, spec_record(str(other), 0.01, "axis"))
    assert resolve_tool("pencil") is get_tool("pencil")
    assert tool_from_record(rec).name == "capsule"


def test_a_mesh_named_like_a_built_in_is_refused(tmp_path, capsys):
    stl = write_capsule(tmp_path / "pencil.stl")
    argv = ["generate", "--objects", str(stl), "--tool-scale", "0.001", "--out", str(tmp_path / "d")]
    assert main([*argv, "--episodes", "1", "--frames", "2"]) == 2
    assert "its tool name 'pencil' (from the file's name) is a built-in tool's" in _one_line_error(capsys)


@pytest.mark.slow
def test_a_manifest_without_tool_records_finds_the_mesh_in_the_episodes(capsule_data, tmp_path):
    """`kinefuse data index` (or a manifest from before records) keeps no "tools": the episodes' sim config
    still names the mesh, its scale and symmetry."""
    import shutil

    from kinefuse.data.io import dataset_tool

    stl, data = capsule_data
    copy = tmp_path / "data"
    shutil.copytree(data, copy)
    (copy / "manifest.json").unlink()
    assert main(["data", "index", str(copy)]) == 0
    assert "tools" not in json.loads((copy / "manifest.json").read_text())
    tool = dataset_tool(copy)
    assert tool.name == "capsule" and tool.symmetry == "axis" and np.isclose(tool.length, 0.136, atol=1e-6)
