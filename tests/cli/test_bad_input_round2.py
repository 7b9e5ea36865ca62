"""Issue 37, the command line: the last tracebacks (evaluate --frames 0, an episode file with a flipped
metadata bit), the exit-0 runs on bad input (--jump-mm -1 / nan, --resume with nothing to resume) and the
misleading messages (a NaN vertex, an unwritable export folder, a broken topics YAML): each one line, exit 2,
naming the input."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from kinefuse.cli.main import main
from kinefuse.data import io
from kinefuse.errors import InputError


def _err_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err


@pytest.fixture(scope="module")
def episode(tiny_data) -> Path:
    return sorted(tiny_data.glob("test_*.h5"))[0]


@pytest.mark.parametrize("mode", ["perframe", "components"])
@pytest.mark.parametrize("n", ["0", "-3"])
def test_evaluate_frames_must_be_positive(tiny_run, tiny_data, mode, n, capsys):
    argv = ["evaluate", "--run", str(tiny_run), "--data", str(tiny_data), "--mode", mode, "--frames", n]
    assert main(argv) == 2
    assert f"--frames {n}: expected an integer >= 1" in _err_line(capsys)


def test_perframe_api_refuses_zero_frames(tiny_run, tiny_data):
    from kinefuse.data.dataset import FrameDataset
    from kinefuse.eval.evaluate import perframe
    from kinefuse.models.checkpoint import load_run
    from kinefuse.objects import get_tool

    model, _ = load_run(tiny_run)
    with pytest.raises(InputError, match="n_frames: expected an integer >= 1, got 0"):
        perframe(model, FrameDataset(tiny_data, split="test"), get_tool("pencil"), (0.0,), 0)


@pytest.mark.parametrize("jump", ["-1", "nan", "inf", "0"])
def test_track_jump_mm_must_be_finite_and_positive(episode, jump, tmp_path, capsys):
    argv = ["track", "--episode", str(episode), "--checkpoint", "kinefuse-cpu", "--out", str(tmp_path / "t")]
    assert main([*argv, "--jump-mm", jump]) == 2
    assert f"--jump-mm {float(jump)}: must be a finite number of millimetres > 0" in _err_line(capsys)
    assert not (tmp_path / "t").exists()


def test_train_resume_without_a_run_is_refused(tiny_data, tmp_path, capsys):
    out = tmp_path / "nothing-here"
    argv = ["train", "--encoder", "vonly", "--preset", "smoke", "--data", str(tiny_data), "--out", str(out),
            "--steps", "1", "--batch-size", "2", "--workers", "0", "--no-bf16", "--resume"]  # fmt: skip
    assert main(argv) == 2
    assert f"--resume: --out {out} holds no run to resume" in _err_line(capsys)
    assert not out.exists()
    out.mkdir()  # an empty folder holds no run either
    assert main(argv) == 2
    assert "holds no run to resume" in _err_line(capsys)
    assert not list(out.iterdir())


def test_generate_resume_of_a_missing_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "missing"
    assert main(["generate", "--out", str(out), "--episodes", "1", "--frames", "2", "--resume"]) == 2
    assert f"--resume: --out {out} does not exist, so there is nothing to resume" in _err_line(capsys)
    assert not out.exists()


def test_manip_train_resume_without_a_run_is_refused(tmp_path):
    from kinefuse.control.policy import PPOConfig, train_policy

    with pytest.raises(InputError, match="--resume: --out .* holds no policy run to resume"):
        train_policy(tmp_path / "none", PPOConfig(timesteps=64, n_envs=1), resume=True, log=lambda *a: None)
    assert not (tmp_path / "none").exists()


def test_a_nan_vertex_is_named_not_taken_for_a_size(tmp_path, capsys):
    obj = tmp_path / "nan.obj"
    obj.write_text("v 0 0 0\nv 0.01 0 0\nv 0 0.01 0\nv 0 0 nan\nv 0 0 0.1\n"
                   "f 1 2 3\nf 1 2 5\nf 1 3 5\nf 2 3 5\nf 1 2 4\n")  # fmt: skip
    assert main(["generate", "--out", str(tmp_path / "d"), "--episodes", "1", "--frames", "2",
                 "--objects", str(obj)]) == 2  # fmt: skip
    err = _err_line(capsys)
    assert f"mesh path {str(obj)!r}: vertex 4 (of 5) is NaN or inf" in err and " m long" not in err


def test_export_to_an_unwritable_folder_names_out(tiny_data, readonly_dir, capsys):
    out = readonly_dir / "ep.mcap"
    assert main(["data", "export", str(tiny_data), "--episode", "test_00000", "--out", str(out)]) == 2
    err = _err_line(capsys)
    assert f"--out {out}: folder {readonly_dir} is not writable" in err and ".tmp" not in err


def test_a_broken_topics_yaml_is_one_line(tmp_path):
    from kinefuse.data.ros import load_topic_map

    p = tmp_path / "topics.yaml"
    p.write_text("color: /camera/color\n  depth: [b\n")
    with pytest.raises(InputError) as info:
        load_topic_map(p)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"--topics {p}: not valid YAML (line 2, column ")


def _metadata_flip(src: Path, dst: Path) -> Path:
    """A copy of `src` with one bit of its HDF5 metadata flipped (the first seeded flip in its first 4 KB
    that breaks reading its structure)."""
    data = src.read_bytes()
    rng = np.random.default_rng(0)
    for _ in range(500):
        b = bytearray(data)
        b[int(rng.integers(4096))] ^= 1 << int(rng.integers(8))
        dst.write_bytes(bytes(b))
        try:
            io.EpisodeReader(dst).close()
        except InputError as exc:
            if "corrupt episode file (HDF5 metadata" in str(exc):
                return dst
    pytest.fail("no metadata flip found")


@pytest.mark.parametrize("fmt", [1, 2])
def test_an_episode_with_a_flipped_metadata_bit(episode, tmp_path, fmt, write_format1, capsys):
    src = episode
    if fmt == 1:  # as written before the checksums
        arrays, attrs = io.read_episode(episode)
        src = tmp_path / "old.h5"
        write_format1(src, arrays, attrs)
    bad = _metadata_flip(src, tmp_path / "bad.h5")
    commands = [
        ["track", "--episode", str(bad), "--checkpoint", "kinefuse-cpu", "--out", str(tmp_path / "t")],
        ["data", "show", str(bad), "--out", str(tmp_path / "sheet.png")],
        ["data", "export", str(bad), "--out", str(tmp_path / "ep.mcap")],
    ]
    for argv in commands:
        assert main(argv) == 2, argv
        assert f"{bad}: corrupt episode file (HDF5 metadata" in _err_line(capsys)
    assert not (tmp_path / "sheet.png").exists() and not (tmp_path / "ep.mcap").exists()
    shutil.rmtree(tmp_path / "t", ignore_errors=True)
