"""docs/hand.md, "Bring your own hand": its commands, run as written on an Allegro-like package in its maker's
layout under $ROS_WS/src (the same steps a user takes)."""

from __future__ import annotations

import json
import os
import re
import shlex

import pytest

from kinefuse.cli.main import main

from .conftest import write_allegro_package


@pytest.mark.slow
def test_the_documented_steps(tmp_path, monkeypatch, capsys, doc_commands):
    ws = tmp_path / "ros_ws"
    write_allegro_package(ws / "src")
    monkeypatch.setenv("ROS_WS", str(ws))
    monkeypatch.setenv("DATA", str(tmp_path / "data"))
    monkeypatch.setenv("KINEFUSE_MESH_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    commands = doc_commands("hand.md", "Bring your own hand")
    assert [c.split()[0] for c in commands] == ["export", "kinefuse", "kinefuse"]
    for line in commands:
        words = shlex.split(os.path.expandvars(line))
        if words[0] == "export":
            name, value = words[1].split("=", 1)
            monkeypatch.setenv(name, value)
            continue
        assert main(words[1:]) == 0, line
    err = capsys.readouterr().err
    assert re.search(r"grasp: 0 of 2 episodes dropped the tool \(0 retried\)", err), err
    manifest = json.loads((tmp_path / "data" / "manifest.json").read_text())
    assert manifest["hand"]["signature"]["name"] == "allegro_hand_right"
    assert all(e["contact_share"] > 0.5 for e in manifest["episodes"])
