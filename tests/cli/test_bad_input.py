"""Issue 16: every bad input a one-line error naming it with exit code 2, never a traceback; corrupt files
(flipped bytes, garbage weights, a broken training state) refused before any work is done on them."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from kinefuse import fileio
from kinefuse.cli.main import main
from kinefuse.data import io
from kinefuse.data.dataset import FrameDataset
from kinefuse.errors import InputError


def _err_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err


@pytest.fixture()
def a_file(tmp_path) -> Path:
    p = tmp_path / "taken"
    p.write_text("a file, not a folder\n")
    return p


def _train_argv(data, out, *extra):
    return ["train", "--encoder", "vonly", "--preset", "smoke", "--data", str(data), "--out", str(out),
            "--steps", "1", "--batch-size", "2", "--workers", "0", "--no-bf16", *extra]  # fmt: skip


def _out_argv(cmd: str, out: Path, tiny_data: Path) -> list[str]:
    ep = str(sorted(tiny_data.glob("test_*.h5"))[0])
    return {
        "train": _train_argv(tiny_data, out),
        "experiment": ["experiment", "--preset", "smoke", "--out", str(out)],
        "track": ["track", "--episode", ep, "--checkpoint", "kinefuse-cpu", "--out", str(out)],
        "demo": ["demo", "--out", str(out)],
        "manip train": ["manip", "train", "--out", str(out)],
    }[cmd]


@pytest.mark.parametrize("cmd", ["train", "experiment", "track", "demo", "manip train"])
def test_out_that_is_an_existing_file(cmd, a_file, tiny_data, capsys):
    assert main(_out_argv(cmd, a_file, tiny_data)) == 2
    err = _err_line(capsys)
    assert f"--out {a_file}: exists and is not a folder" in err


@pytest.mark.parametrize("cmd", ["train", "track"])
def test_out_under_a_file_or_in_a_read_only_folder(cmd, a_file, readonly_dir, tiny_data, capsys):
    assert main(_out_argv(cmd, a_file / "run", tiny_data)) == 2
    assert "is a file, not a folder" in _err_line(capsys)
    assert main(_out_argv(cmd, readonly_dir / "run", tiny_data)) == 2
    assert "not writable" in _err_line(capsys)
    assert main(_out_argv(cmd, readonly_dir, tiny_data)) == 2
    assert f"--out {readonly_dir}: folder is not writable" in _err_line(capsys)


def test_data_index_of_a_missing_or_read_only_dataset(tmp_path, tiny_data, monkeypatch, capsys):
    assert main(["data", "index", str(tmp_path / "nope")]) == 2
    assert f"{tmp_path / 'nope'}: no such dataset folder" in _err_line(capsys)
    ds = tmp_path / "ds"
    shutil.copytree(tiny_data, ds, ignore=shutil.ignore_patterns(".cache"))

    def refuse(path, obj):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(io, "atomic_write_json", refuse)  # a read-only dataset, also when run as root
    assert main(["data", "index", str(ds)]) == 2
    assert f"{ds}: cannot write manifest.json (Permission denied)" in _err_line(capsys)


@pytest.mark.parametrize("lr", ["nan", "inf", "-1", "0"])
def test_train_lr_must_be_finite_and_positive(lr, tmp_path, tiny_data, capsys):
    assert main(_train_argv(tiny_data, tmp_path / "run", "--lr", lr)) == 2
    assert f"--lr {float(lr)}: must be a finite number > 0" in _err_line(capsys)


def test_train_epochs_nan_is_refused(tmp_path, tiny_data, capsys):
    argv = _train_argv(tiny_data, tmp_path / "run")
    argv[argv.index("--steps") : argv.index("--steps") + 2] = ["--epochs", "nan"]
    assert main(argv) == 2
    assert "--epochs nan: must be a finite number > 0" in _err_line(capsys)


def _copy_run(tiny_run, dst: Path) -> Path:
    shutil.copytree(tiny_run, dst, ignore=shutil.ignore_patterns("tb"))
    return dst


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty"])
def test_garbage_or_truncated_weights_for_evaluate_and_track(damage, tiny_run, tiny_data, tmp_path, capsys):
    run = _copy_run(tiny_run, tmp_path / "run")
    w = run / "model.safetensors"
    data = w.read_bytes()
    w.write_bytes(
        {"garbage": np.random.default_rng(0).bytes(4096), "truncated": data[: len(data) // 2], "empty": b""}[
            damage
        ]
    )
    argv = ["evaluate", "--run", str(run), "--data", str(tiny_data), "--mode", "perframe", "--frames", "1"]
    assert main(argv) == 2
    assert f"{w}: not a readable safetensors file" in _err_line(capsys)
    ep = str(sorted(tiny_data.glob("test_*.h5"))[0])
    assert main(["track", "--episode", ep, "--checkpoint", str(run), "--out", str(tmp_path / "t")]) == 2
    assert f"{w}: not a readable safetensors file" in _err_line(capsys)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty"])
def test_corrupt_train_state_on_resume(damage, tiny_run, tiny_data, tmp_path, capsys):
    run = _copy_run(tiny_run, tmp_path / "run")
    st = run / "train_state.pt"
    data = st.read_bytes()
    st.write_bytes(
        {"garbage": np.random.default_rng(0).bytes(4096), "truncated": data[: len(data) // 2], "empty": b""}[
            damage
        ]
    )
    (run / "config.json").unlink()  # so that --resume does not first refuse the differing arguments
    assert main(_train_argv(tiny_data, run, "--resume")) == 2
    assert f"{st}: corrupt or truncated training state" in _err_line(capsys)


def _flipped_copy(tiny_data, dst: Path, name: str) -> Path:
    """A copy of the dataset with bytes of one episode file flipped in place (same size)."""
    shutil.copytree(tiny_data, dst, ignore=shutil.ignore_patterns(".cache"))
    p = dst / name
    data = bytearray(p.read_bytes())
    for k in range(len(data) // 2, len(data) // 2 + 64):
        data[k] ^= 0xFF
    p.write_bytes(bytes(data))
    assert p.stat().st_size == (tiny_data / name).stat().st_size
    return dst


def test_flipped_episode_is_refused_before_a_training_step(tiny_data, tmp_path, capsys):
    ds = _flipped_copy(tiny_data, tmp_path / "ds", "train_00001.h5")
    out = tmp_path / "run"
    assert main(_train_argv(ds, out)) == 2
    assert f"{ds / 'train_00001.h5'}: sha256 differs from the manifest" in _err_line(capsys)
    assert not (out / "metrics.jsonl").exists() and not (out / "checkpoint.json").exists()
    with pytest.raises(InputError, match="train_00001.h5: sha256 differs"):
        FrameDataset(ds, split="train")
    assert len(FrameDataset(ds, split="test")) > 0  # only the episodes served are read and checked
    assert len(FrameDataset(ds, split="train", verify=False)) > 0


@pytest.mark.slow
def test_flipped_episode_is_refused_by_data_stats_and_show(tiny_data, tmp_path, capsys):
    ds = _flipped_copy(tiny_data, tmp_path / "ds", "test_00000.h5")
    assert main(["data", "stats", str(ds)]) == 2
    assert "test_00000.h5: sha256 differs from the manifest" in _err_line(capsys)
    sheet = tmp_path / "sheet.png"
    assert main(["data", "show", str(ds), "--episode", "test_00000", "--out", str(sheet)]) == 2
    assert "test_00000.h5: sha256 differs from the manifest" in _err_line(capsys)
    assert not sheet.exists()
    assert main(["data", "show", str(ds), "--episode", "train_00000", "--out", str(sheet)]) == 0
    capsys.readouterr()


@pytest.mark.slow
def test_lone_episode_file_with_negative_depth_is_refused_by_show(tiny_data, tmp_path, capsys):
    import h5py

    p = tmp_path / "ep.h5"
    shutil.copy(sorted(tiny_data.glob("test_*.h5"))[0], p)
    with h5py.File(p, "r+") as f:
        d = f["depth"][0]
        d[3, 3] = -1.0
        f["depth"][0] = d
    assert main(["data", "show", str(p), "--out", str(tmp_path / "sheet.png")]) == 2
    assert "frame 0: array 'depth' has negative values" in _err_line(capsys)


def test_os_errors_about_a_file_are_one_line_exit_2(monkeypatch, tmp_path, capsys):
    import kinefuse.data.stats as stats

    def boom(root, verify=True):
        raise PermissionError(13, "Permission denied", str(tmp_path / "x.h5"))

    monkeypatch.setattr(stats, "dataset_stats", boom)
    assert main(["data", "stats", str(tmp_path)]) == 2
    assert f"error: {tmp_path / 'x.h5'}: Permission denied" in _err_line(capsys)


def test_check_output_dir_creates_nothing(tmp_path):
    out = tmp_path / "a" / "b"
    assert fileio.check_output_dir(out) == out and not (tmp_path / "a").exists()
    assert fileio.check_output_dir(tmp_path) == tmp_path and not list(tmp_path.iterdir())
