"""`kinefuse generate` end to end on real tiny episodes (few frames, 64x48 images).

Contents, determinism across worker counts, resume after an interruption, and the readers on the result.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from kinefuse import schema as S
from kinefuse.cli.main import main
from kinefuse.data import generate as G
from kinefuse.data import io
from kinefuse.data.dataset import FrameDataset
from kinefuse.data.haptics import haptic_tensors
from kinefuse.sim import constants as C
from kinefuse.sim.motions import GUIDE_FORCE_MAX_N

TINY = dict(
    episodes=2, frames=3, test_episodes=1, occluders="mixed", occluded_fraction=0.5, width=64, height=48
)


def _digests(root) -> dict[str, str]:
    return {e["file"]: e["sha256"] for e in io.read_manifest(root)["episodes"]}


def _without_bytes(counts: dict) -> dict:
    """Manifest counts without file sizes, which vary with the LZF bytes (see _assert_same_dataset)."""
    return {k: _without_bytes(v) if isinstance(v, dict) else v for k, v in counts.items() if k != "bytes"}


def _assert_same_dataset(a, b) -> None:
    """The same episodes with bitwise identical arrays and attributes; names what differs otherwise.

    File bytes may differ: the LZF filter (liblzf) leaves its hash table uninitialised, so the compressed
    bytes depend on memory contents while decompressing to exactly the same arrays.
    """
    da, db = _digests(a), _digests(b)
    assert sorted(da) == sorted(db), f"different episode files: {sorted(da)} vs {sorted(db)}"
    diffs = []
    for name in sorted(da):
        (xa, aa), (xb, ab) = io.read_episode(a / name), io.read_episode(b / name)
        for k in sorted(set(xa) | set(xb)):
            if k not in xa or k not in xb or xa[k].dtype != xb[k].dtype or not np.array_equal(xa[k], xb[k]):
                diffs.append(f"{name}:{k}")
        diffs += [f"{name}:attr {k}" for k in sorted(set(aa) | set(ab)) if str(aa.get(k)) != str(ab.get(k))]
    assert not diffs, f"datasets differ: {', '.join(diffs)}"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("gen") / "tiny"
    summary = G.generate(root, seed=5, workers=1, progress=False, **TINY)
    return root, summary


@pytest.mark.slow
def test_contents(tiny):
    root, summary = tiny
    m = io.check_manifest(root)
    assert summary["generated"] == 3 and summary["reused"] == 0
    c = m["counts"]
    assert (c["episodes"], c["occluded_episodes"], c["by_split"]["test"]["episodes"]) == (3, 1, 1)
    assert m["generate_args"]["seed"] == 5 and m["complete"]
    assert [e["file"] for e in m["episodes"]] == ["train_00000.h5", "train_00001.h5", "test_00000.h5"]
    assert m["seeds"]["train"] == [G.episode_seed(5, "train", i) for i in range(2)]
    for e in m["episodes"]:
        attrs = io.verify_episode(root / e["file"])
        arrays, _ = io.read_episode(root / e["file"])
        assert arrays[S.RGB].shape == (3, 48, 64, 3) and arrays[S.DEPTH].dtype == np.float32
        assert attrs[S.ATTR_SEED] == e["seed"] and attrs[S.ATTR_SPLIT] == e["split"]
        assert S.is_occluded(attrs) == (e["file"] == "train_00001.h5")
        J = arrays[S.JOINT_POS].shape[1]
        assert len(json.loads(attrs[S.ATTR_JOINT_FINGER])) == J
        assert haptic_tensors(arrays).shape == (3, J, 4, 7)
        assert np.all(arrays[S.DEPTH] >= 0) and arrays[S.MASK].max() <= 1


@pytest.mark.slow
def test_two_workers_give_identical_files(tiny, tmp_path):
    root, _ = tiny
    out = tmp_path / "w2"
    G.generate(out, seed=5, workers=2, progress=False, **TINY)
    _assert_same_dataset(out, root)


@pytest.mark.slow
def test_resume_after_interrupt_matches(tiny, tmp_path, monkeypatch):
    root, _ = tiny
    out = tmp_path / "resumed"
    real = G.run_episode
    calls = {"n": 0}

    def interrupted(task):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(G, "run_episode", interrupted)
    with pytest.raises(KeyboardInterrupt):
        G.generate(out, seed=5, workers=1, progress=False, **TINY)
    monkeypatch.setattr(G, "run_episode", real)
    assert not io.read_manifest(out)["complete"]
    with pytest.raises(Exception, match="incomplete dataset"):
        io.check_manifest(out)
    # leftovers of a killed writer and a corrupt file are cleaned up / redone
    (out / ".test_00000.h5.tmp-1-abcd.h5").write_bytes(b"partial")
    (out / "test_00000.h5").write_bytes(b"garbage")
    # a different argument is refused
    assert main(["generate", "--out", str(out), "--episodes", "3", "--frames", "3", "--resume"]) == 2
    summary = G.generate(out, seed=5, workers=1, resume=True, progress=False, **TINY)
    assert (summary["reused"], summary["generated"]) == (1, 2)
    _assert_same_dataset(out, root)
    assert sorted(p.name for p in out.iterdir()) == sorted([*_digests(root), io.MANIFEST_NAME])
    # resuming a complete dataset does nothing
    again = G.generate(out, seed=5, workers=1, resume=True, progress=False, **TINY)
    assert (again["reused"], again["generated"]) == (3, 0)


@pytest.mark.slow
def test_readers_on_generated_data(tiny, tmp_path, capsys):
    root, _ = tiny
    ds = FrameDataset(root, split="train")
    assert len(ds) == 6
    item = ds[4]
    assert item["rgb"].shape == (48, 64, 3) and item["episode"] == "train_00001" and item["frame"] == 1
    assert len(FrameDataset(root, split="test")) == 3
    assert main(["data", "stats", str(root), "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats["all"]["frames"] == 9 and stats["all"]["occluded_frames"] == 3
    sup = stats["all"]["tool_support"]  # the guided motion: the simulator carries part of the weight
    lo, hi = C.TOOL_GRAVCOMP_RANGE
    assert sup["motions"] == {"guided": 3} and lo <= sup["weight_compensated"]["min"] <= hi
    assert sup["guide_force_max_N"] == GUIDE_FORCE_MAX_N
    png = tmp_path / "sheet.png"
    assert main(["data", "show", str(root), "--episode", "1", "--out", str(png)]) == 0
    assert png.stat().st_size > 10_000


@pytest.mark.slow
def test_cli_generate_with_preset_overrides(tmp_path, capsys):
    out = tmp_path / "p"
    argv = ["generate", "--preset", "paper-data", "--out", str(out), "--episodes", "1", "--frames", "2"]
    argv += ["--val-episodes", "0", "--test-episodes", "1", "--width", "32", "--height", "24", "--json"]
    assert main(argv) == 0
    cap = capsys.readouterr()
    summary = json.loads(cap.out)
    assert summary["counts"]["episodes"] == 2 and summary["counts"]["frames"] == 4
    m = io.check_manifest(out)
    assert m["generate_args"]["occluders"] == "mixed" and m["generate_args"]["frames"] == 2
    assert "2 episodes, 4 frames" in cap.err


@pytest.mark.slow
def test_shards_merge_to_the_same_dataset(tiny, tmp_path):
    root, _ = tiny
    merged = tmp_path / "merged"
    merged.mkdir()
    for k in range(2):
        part = tmp_path / f"shard{k}"
        G.generate(part, seed=5, workers=1, progress=False, shard=(k, 2), **TINY)
        assert io.check_manifest(part)["generate_args"]["shard"] == f"{k}/2"
        for p in io.list_episode_files(part):
            p.rename(merged / p.name)
    assert main(["data", "index", str(merged)]) == 0
    _assert_same_dataset(merged, root)
    assert _without_bytes(io.check_manifest(merged)["counts"]) == _without_bytes(
        io.read_manifest(root)["counts"]
    )
