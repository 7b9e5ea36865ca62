"""`kinefuse data merge`: several dataset folders as one, each episode under its source's prefix."""

from __future__ import annotations

import pytest

from kinefuse.cli.main import main
from kinefuse.data import io
from kinefuse.data.dataset import FrameDataset
from kinefuse.data.merge import merge_datasets
from kinefuse.errors import InputError


@pytest.fixture(scope="module")
def other_data(tmp_path_factory):
    """A second tiny dataset like `tiny_data` (our hand, the pencil, 96x72), its own seed: 1 train, 1 val."""
    from kinefuse.data.generate import generate

    out = tmp_path_factory.mktemp("other") / "other"
    generate(out, episodes=1, frames=4, val_episodes=1, width=96, height=72, seed=4, progress=False)
    return out


def test_merged_folder_serves_both_sources_under_their_prefixes(tiny_data, other_data, tmp_path):
    out = tmp_path / "both"
    m = merge_datasets([tiny_data, other_data], out, prefixes=["tiny", "other"])
    a, b = io.read_manifest(tiny_data), io.read_manifest(other_data)
    assert m["counts"]["episodes"] == a["counts"]["episodes"] + b["counts"]["episodes"]
    for split in ("train", "val", "test"):
        want = a["counts"]["by_split"][split]["frames"] + b["counts"]["by_split"][split]["frames"]
        assert m["counts"]["by_split"][split]["frames"] == want
    ids = {e["episode_id"] for e in m["episodes"]}
    assert "tiny-train_00000" in ids and "other-train_00000" in ids
    # the files are the sources' bytes (hard links here): the recorded checksums hold and verify
    src = tiny_data / a["episodes"][0]["file"]
    assert (out / f"tiny-{a['episodes'][0]['file']}").stat().st_ino == src.stat().st_ino
    io.check_manifest(out, checksums=True)
    frames = FrameDataset(out, split="train")
    assert (
        len(frames) == a["counts"]["by_split"]["train"]["frames"] + b["counts"]["by_split"]["train"]["frames"]
    )
    assert {frames[0]["episode"], frames[len(frames) - 1]["episode"]} <= ids
    assert m["generate_args"]["merged"][1]["prefix"] == "other"


def test_merge_refuses_what_would_mix_wrongly(tiny_data, other_data, tri_data, tmp_path):
    from kinefuse.data.generate import generate

    small_data = tmp_path / "small"
    generate(small_data, episodes=1, frames=2, width=64, height=48, seed=6, progress=False)
    with pytest.raises(InputError, match="another hand"):
        merge_datasets([tiny_data, tri_data], tmp_path / "hands", prefixes=["ours", "tri"])
    with pytest.raises(InputError, match="64x48 px"):
        merge_datasets([tiny_data, small_data], tmp_path / "sizes", prefixes=["a", "b"])
    with pytest.raises(InputError, match="share seed"):  # the same episodes twice
        merge_datasets([tiny_data, tiny_data], tmp_path / "twice", prefixes=["a", "b"])
    assert not (tmp_path / "twice").exists()  # refused before any file is placed
    with pytest.raises(InputError, match="own prefix"):
        merge_datasets([tiny_data, tiny_data], tmp_path / "same")
    with pytest.raises(InputError, match="two or more"):
        merge_datasets([tiny_data], tmp_path / "one")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x.txt").write_text("x")
    with pytest.raises(InputError, match="not empty"):
        merge_datasets([tiny_data, other_data], tmp_path / "full")
    with pytest.raises(InputError, match="no manifest"):
        merge_datasets([tiny_data, tmp_path / "full"], tmp_path / "nomanifest")


def test_cli_merge_reports_one_line_and_exit_2(tiny_data, other_data, tri_data, tmp_path, capsys):
    assert main(["data", "merge", str(tiny_data), str(other_data), "--out", str(tmp_path / "m")]) == 0
    assert "merged" in capsys.readouterr().err
    assert (
        main(
            [
                "data",
                "merge",
                str(tiny_data),
                str(tri_data),
                "--out",
                str(tmp_path / "bad"),
                "--prefix",
                "a",
                "b",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "another hand" in err[0]


@pytest.mark.slow
def test_a_run_trains_on_a_merged_folder(tiny_data, other_data, tiny_trainer, tmp_path):
    merge_datasets([tiny_data, other_data], tmp_path / "m", prefixes=["tiny", "other"])
    summary = tiny_trainer(tmp_path / "m", tmp_path / "run")
    assert summary["steps"] == 2


def test_a_merge_that_fails_while_placing_leaves_no_folder(tiny_data, other_data, tmp_path, monkeypatch):
    import errno

    import kinefuse.data.merge as merge

    real, calls = merge._place, []

    def flaky(src, dst):
        calls.append(dst)
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(src, dst)

    monkeypatch.setattr(merge, "_place", flaky)
    with pytest.raises(InputError, match="cannot place .*No space left"):
        merge_datasets([tiny_data, other_data], tmp_path / "m", prefixes=["a", "b"])
    assert not (tmp_path / "m").exists()
    calls.clear()
    (tmp_path / "kept").mkdir()  # an empty folder given as --out stays, emptied
    with pytest.raises(InputError):
        merge_datasets([tiny_data, other_data], tmp_path / "kept", prefixes=["a", "b"])
    assert (tmp_path / "kept").is_dir() and not any((tmp_path / "kept").iterdir())


def test_a_source_without_episodes_is_refused(tiny_data, tmp_path):
    import json

    empty = tmp_path / "empty"
    empty.mkdir()
    m = io.read_manifest(tiny_data)
    (empty / "manifest.json").write_text(json.dumps({**m, "episodes": []}))
    with pytest.raises(InputError, match="lists no episodes"):
        merge_datasets([tiny_data, empty], tmp_path / "m", prefixes=["a", "b"])
