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


def test_stage_time_adds_up_across_a_failed_and_a_resumed_call(tmp_path):
    import time

    import pytest

    def fails(d):
        time.sleep(0.2)
        raise KeyboardInterrupt  # Ctrl-C in the middle of a stage

    cache = StageCache(tmp_path, log=lambda m: None)
    with pytest.raises(KeyboardInterrupt):
        cache.run("train", {"lr": 1}, fails)
    rec = cache.run("train", {"lr": 1}, _recording_work()[1])
    assert len(rec["calls_s"]) == 2 and rec["calls_s"][0] >= 0.2
    assert rec["wall_s"] == pytest.approx(sum(rec["calls_s"]), abs=0.02) and rec["wall_s"] >= 0.2
    assert not (tmp_path / "train" / "calls.json").exists()  # the count is in the record now
    with pytest.raises(KeyboardInterrupt):
        cache.run("other", {"lr": 1}, fails)
    rec = cache.run("other", {"lr": 2}, _recording_work()[1])  # other inputs: the failed call is not counted
    assert len(rec["calls_s"]) == 1 and rec["wall_s"] < 0.2


def test_a_killed_call_leaves_its_time_behind(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    script = (
        "import sys, time\n"
        "import kinefuse.experiment.stages as st\n"
        "st.HEARTBEAT_S = 0.05\n"
        "st.StageCache(sys.argv[1], log=lambda m: None).run('s', {}, lambda d: time.sleep(30))\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script, str(tmp_path)])
    calls = tmp_path / "s" / "calls.json"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (
        calls.is_file() and json.loads(calls.read_text() or "{}").get("calls_s", [0])[0] >= 0.3
    ):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    rec = StageCache(tmp_path, log=lambda m: None).run("s", {}, _recording_work()[1])
    assert len(rec["calls_s"]) == 2 and rec["calls_s"][0] >= 0.3
