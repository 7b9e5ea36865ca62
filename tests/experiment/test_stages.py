import json

from kinefuse.experiment.stages import STAGE_FILE, StageCache


def _recording_work():
    """(calls, work): a stage function that writes out.txt and records each stage it ran in."""
    calls = []

    def work(d):
        calls.append(d.name)
        (d / "out.txt").write_text("x")
        return ["out.txt"]

    return calls, work


def test_stage_runs_once_and_reruns_when_inputs_change(tmp_path):
    calls, work = _recording_work()

    cache = StageCache(tmp_path, log=lambda m: None)
    rec = cache.run("train", {"lr": 1e-3}, work)
    assert rec["wall_s"] >= 0 and rec["machine"]["cores"] >= 1 and "command" in rec
    cache.run("train", {"lr": 1e-3}, work)
    assert calls == ["train"]
    cache.run("train", {"lr": 2e-3}, work)
    assert calls == ["train", "train"]


def test_stage_with_missing_output_or_broken_record_is_redone(tmp_path):
    calls, work = _recording_work()

    cache = StageCache(tmp_path, log=lambda m: None)
    cache.run("s", {}, work)
    (tmp_path / "s" / "out.txt").unlink()
    cache.run("s", {}, work)
    (tmp_path / "s" / STAGE_FILE).write_text("{broken")
    cache.run("s", {}, work)
    assert len(calls) == 3
    assert json.loads((tmp_path / "s" / STAGE_FILE).read_text())["name"] == "s"


def test_unselected_stage_is_left_with_its_key_and_selected_ones_run(tmp_path):
    calls, work = _recording_work()

    StageCache(tmp_path, log=lambda m: None).run("train-a", {"lr": 1}, work)  # done before the split
    cache = StageCache(tmp_path, log=lambda m: None, select=("eval-*",))
    done = cache.run("train-a", {"lr": 1}, work)  # done stages are returned whatever the selection
    left = cache.run("manip-a", {"n": 3}, work)
    ran = cache.run("eval-a", {"up": done["key"]}, work)
    assert calls == ["train-a", "eval-a"]
    assert not done.get("skipped") and not ran.get("skipped")
    assert left["skipped"] and not (tmp_path / "manip-a").exists()
    assert left["key"] == StageCache(tmp_path, log=lambda m: None).run("manip-a", {"n": 3}, work)["key"]


def test_patterns_that_match_no_stage_are_reported(tmp_path):
    calls, work = _recording_work()
    cache = StageCache(tmp_path, log=lambda m: None, select=("eval-*", "evl-*"))
    cache.run("eval-a", {}, work)
    cache.run("train-a", {}, work)
    assert cache.unmatched() == ["evl-*"] and calls == ["eval-a"]
    assert StageCache(tmp_path, log=lambda m: None).unmatched() == []  # no selection: nothing to report
