"""Issue 36: a `--json` command prints only its JSON on stdout; progress and log lines (a training run's
validation lines among them) go to stderr. Captured at the file-descriptor level, so output of child
processes and of C code would count too."""

import json

import pytest

from kinefuse.cli.main import main


def _only_json(capfd, argv: list[str]) -> dict:
    assert main(argv) == 0
    out, err = capfd.readouterr()
    return json.loads(out), err  # raises on anything before or after the one JSON document


def test_train_json_prints_only_json_and_logs_validation_to_stderr(tiny_data, tmp_path, capfd):
    argv = ["train", "--encoder", "vonly", "--preset", "smoke", "--data", str(tiny_data), "--out",
            str(tmp_path / "run"), "--steps", "1", "--batch-size", "2", "--workers", "0", "--no-bf16",
            "--val-frames", "1", "--json"]  # fmt: skip
    summary, err = _only_json(capfd, argv)
    assert summary["steps"] == 1 and "val_add_cm" in summary["last"]
    assert "step 1: val ADD" in err  # the validation line of the last step: on stderr, not lost


@pytest.mark.slow
def test_bench_train_json_prints_only_json(capfd):
    result, err = _only_json(capfd, ["bench", "train", "--preset", "smoke", "--quick", "--json"])
    assert result["preset"] == "smoke" and result["workers0/pairs_per_s"] > 0
    assert "val ADD" in err
