"""docs/dataset.md, "Bring your own tool": its commands, run as written on a capsule in millimetres written by
trimesh (the steps a user takes: generate with the mesh, then train, evaluate and track with nothing more)."""

from __future__ import annotations

import json
import os
import re
import shlex

import pytest

from kinefuse.cli.main import main

from .test_tool_by_path import write_capsule


@pytest.mark.slow
def test_the_documented_steps(tmp_path, monkeypatch, capsys, doc_commands):
    mesh = write_capsule(tmp_path / "capsule.stl")
    for name, value in (("MESH", mesh), ("DATA", tmp_path / "data"), ("RUN", tmp_path / "run")):
        monkeypatch.setenv(name, str(value))
    monkeypatch.setenv("OUT", str(tmp_path / "track"))
    commands = doc_commands("dataset.md", "Bring your own tool")
    assert [shlex.split(c)[1] for c in commands] == ["generate", "train", "evaluate", "track"]
    for line in commands:
        words = shlex.split(os.path.expandvars(line))
        assert words[0] == "kinefuse"
        assert main(words[1:]) == 0, line
    err = capsys.readouterr().err
    assert re.search(r"grasp: \d of 4 episodes dropped the tool", err), err
    manifest = json.loads((tmp_path / "data" / "manifest.json").read_text())
    assert manifest["tools"]["capsule"]["signature"]["symmetry"] == "axis"
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["tool_record"] == manifest["tools"]["capsule"]
    assert json.loads((tmp_path / "track" / "summary.json").read_text())["frames"] == 8
