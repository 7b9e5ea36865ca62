"""`generate` planning (seeds, splits, occluder assignment) and argument errors (no simulation needed)."""

from __future__ import annotations

import shutil
from collections import namedtuple
from pathlib import Path

import pytest

from kinefuse.cli.main import main
from kinefuse.config import DATA_PRESETS
from kinefuse.data.generate import (
    GenerateConfig,
    episode_seed,
    is_occluded_index,
    plan_episodes,
)
from kinefuse.errors import InputError


def test_seeds_are_deterministic_and_split_streams_disjoint():
    assert episode_seed(7, "train", 3) == episode_seed(7, "train", 3)
    train = {episode_seed(0, "train", i) for i in range(500)}
    test = {episode_seed(0, "test", i) for i in range(500)}
    val = {episode_seed(0, "val", i) for i in range(500)}
    assert len(train) == len(test) == len(val) == 500
    assert not train & test and not train & val and not val & test
    assert episode_seed(1, "train", 0) != episode_seed(0, "train", 0)
    assert all(0 <= s < 2**63 for s in train)


def test_plan_paper_preset():
    cfg = GenerateConfig(out="/tmp/x", **DATA_PRESETS["paper-data"])
    plan = plan_episodes(cfg)
    train = [t for t in plan if t.split == "train"]
    assert len(train) == 21 and all(t.sim_config["frames"] == 150 for t in plan)
    clean = sum(t.occluders == "none" for t in train) * 150
    occluded = sum(t.occluders == "physical" for t in train) * 150
    assert (clean, occluded) == (2100, 1050)
    assert [t.split for t in plan].count("test") == 6 and [t.split for t in plan].count("val") == 3
    assert Path(plan[0].path).name == "train_00000.h5" and plan[-1].episode_id == "test_00005"
    # the plan (hence every seed) does not depend on workers
    assert plan_episodes(GenerateConfig(out="/tmp/x", workers=2, **DATA_PRESETS["paper-data"])) == plan


def test_mixed_assignment_spreads_evenly():
    occ = [is_occluded_index(i, 1 / 3) for i in range(9)]
    assert occ == [False, False, True] * 3
    assert sum(is_occluded_index(i, 0.5) for i in range(10)) == 5


def test_objects_used_in_turn():
    plan = plan_episodes(GenerateConfig(out="/tmp/x", episodes=4, frames=2, objects=("pencil", "marker")))
    assert [t.tool for t in plan] == ["pencil", "marker", "pencil", "marker"]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(episodes=0), "--episodes"),
        (dict(frames=-1), "--frames"),
        (dict(workers=0), "--workers"),
        (dict(occluders="some"), "--occluders"),
        (dict(objects=("banana",)), "'banana': not a built-in tool"),
        (dict(shard=(2, 2)), "--shard"),
        (dict(seed=-1), "--seed"),
    ],
)
def test_config_errors(kwargs, message):
    args = dict(out="/tmp/x", episodes=1, frames=1) | kwargs
    with pytest.raises(InputError, match=message):
        GenerateConfig(**args)


def test_cli_bad_arguments_exit_2(tmp_path, capsys, monkeypatch):
    def run(*argv):
        code = main(["generate", *argv])
        return code, capsys.readouterr().err

    out = str(tmp_path / "ds")
    code, err = run("--out", out, "--episodes", "0", "--frames", "5")
    assert code == 2 and "--episodes" in err
    code, err = run("--out", out, "--episodes", "1", "--frames", "5", "--objects", "pencil,banana")
    assert code == 2 and "banana" in err
    code, err = run("--out", out, "--frames", "5")
    assert code == 2 and "--episodes: required" in err
    code, err = run("--out", out, "--episodes", "1", "--frames", "5", "--shard", "x")
    assert code == 2 and "--shard" in err
    # an existing non-empty folder without --resume
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "something.txt").write_text("x")
    code, err = run("--out", str(tmp_path / "full"), "--episodes", "1", "--frames", "5")
    assert code == 2 and "use --resume" in err
    # an output path below a regular file cannot be created
    (tmp_path / "afile").write_text("x")
    code, err = run("--out", str(tmp_path / "afile" / "ds"), "--episodes", "1", "--frames", "5")
    assert code == 2 and "cannot create" in err
    # resume of a folder holding a stranger file
    code, err = run("--out", str(tmp_path / "full"), "--episodes", "1", "--frames", "5", "--resume")
    assert code == 2 and "something.txt is not part of this dataset" in err
    # not enough free disk space for the estimate
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**9, 10**9 - 10**6, 10**6))
    code, err = run("--out", str(tmp_path / "small"), "--episodes", "3", "--frames", "150")
    assert code == 2 and "GB free" in err


def test_plan_hard_preset():
    """The hard benchmark: held motion, 200 frames, two thirds of each split with hidden windows and a third
    clean, val and test on their own seed streams of the preset's dataset seed, the pencil."""
    preset = DATA_PRESETS["hard"]
    plan = plan_episodes(GenerateConfig(out="/tmp/x", **preset))
    by = {s: [t for t in plan if t.split == s] for s in ("train", "val", "test")}
    assert {s: len(v) for s, v in by.items()} == {
        "train": preset["episodes"],
        "val": preset["val_episodes"],
        "test": preset["test_episodes"],
    }
    assert all(t.sim_config["frames"] == 200 and t.sim_config["motion"] == "held" for t in plan)
    assert {t.tool for t in plan} == {"pencil"} and {t.occluders for t in plan} == {"none", "windows"}
    for tasks in by.values():
        windows = sum(t.occluders == "windows" for t in tasks)
        assert windows == round(len(tasks) * 2 / 3) or windows == len(tasks) * 2 // 3
        assert tasks[0].occluders == "none"  # spread evenly: clean, windows, windows, ...
    seeds = {s: {t.seed for t in v} for s, v in by.items()}
    assert not seeds["train"] & seeds["test"] and not seeds["val"] & seeds["test"]
    assert plan[0].seed == episode_seed(31, "train", 0)


def test_cli_hard_preset_takes_overrides(tmp_path, monkeypatch):
    """`--preset hard` fills motion, occluders, their share and the seed; flags given win."""
    import kinefuse.data.generate as G

    seen = {}

    def fake_generate(out, **kw):
        seen.update(kw)
        raise SystemExit(0)

    monkeypatch.setattr(G, "generate", fake_generate)
    with pytest.raises(SystemExit):
        main(["generate", "--preset", "hard", "--out", str(tmp_path / "h")])
    assert (seen["motion"], seen["occluders"], seen["seed"], seen["frames"]) == (
        "held",
        "mixed-windows",
        31,
        200,
    )
    assert seen["occluded_fraction"] == pytest.approx(2 / 3) and seen["objects"] == ("pencil",)
    with pytest.raises(SystemExit):
        argv = ["generate", "--preset", "hard", "--out", str(tmp_path / "h"), "--objects", "marker"]
        main(argv + ["--seed", "4", "--motion", "guided", "--occluded-fraction", "1"])
    assert (seen["motion"], seen["seed"], seen["objects"], seen["occluded_fraction"]) == (
        "guided",
        4,
        ("marker",),
        1.0,
    )
    with pytest.raises(SystemExit):
        main(["generate", "--preset", "paper-data", "--out", str(tmp_path / "p")])
    assert (seen["motion"], seen["seed"], seen["occluders"]) == ("guided", 0, "mixed")
    assert seen["occluded_fraction"] == pytest.approx(1 / 3)
