"""Episode files and manifest: round trip, validation, atomicity, checksums."""

from __future__ import annotations

import json
import os

import h5py
import numpy as np
import pytest

from kinefuse import fileio
from kinefuse import schema as S
from kinefuse.data import io
from kinefuse.errors import InputError


def test_round_trip_is_bitwise(tmp_path, fake_episode):
    arrays, attrs = fake_episode(seed=3)
    path = tmp_path / "train_00000.h5"
    digest = io.write_episode(path, arrays, attrs)
    assert digest == fileio.file_sha256(path)
    back, back_attrs = io.read_episode(path)
    assert set(back) == set(S.ARRAY_SPECS)
    for key, spec in S.ARRAY_SPECS.items():
        assert back[key].dtype == spec.dtype, key
        np.testing.assert_array_equal(back[key], np.asarray(arrays[key], dtype=spec.dtype), err_msg=key)
    assert back[S.T_CAM_OBJ].tobytes() == arrays[S.T_CAM_OBJ].tobytes()
    assert back_attrs == attrs
    # image stacks are chunked one frame per chunk and compressed
    with h5py.File(path) as f:
        assert f[S.RGB].chunks == (1, *arrays[S.RGB].shape[1:])
        assert f[S.RGB].compression == "lzf"
        assert f[S.DEPTH].compression == "lzf" and f[S.DEPTH].chunks == (1, 12, 16)


def test_same_episode_gives_identical_files(tmp_path, fake_episode):
    arrays, attrs = fake_episode(seed=4)
    a = io.write_episode(tmp_path / "a.h5", arrays, attrs)
    b = io.write_episode(tmp_path / "b.h5", arrays, attrs)
    assert a == b


@pytest.mark.parametrize(
    "key, change",
    [
        (S.RGB, lambda a: a.astype(np.float32)),
        (S.DEPTH, lambda a: a[:, :, :-1]),
        (S.MASK, lambda a: a * 3),
        (S.VISIBLE_FRACTION, lambda a: a + 2),
        (S.T_CAM_OBJ, lambda a: a * 2),
        (S.JOINT_VEL, lambda a: a[:, :-1]),
        (S.FORCE, lambda a: a + 1.0),
        (S.TIMESTAMPS, lambda a: a[::-1].copy()),
        (S.K, lambda a: a[:2]),
        (S.T_CAM_PALM, lambda a: np.full_like(a, np.nan)),
        (S.PENETRATION_M, lambda a: -a - 1),
    ],
)
def test_validation_names_the_key(fake_episode, key, change):
    arrays, attrs = fake_episode()
    arrays[key] = change(arrays[key])
    with pytest.raises(InputError, match=repr(key)):
        S.validate_episode(arrays, attrs, where="ep")


def test_validation_of_attrs_and_missing_keys(fake_episode):
    arrays, attrs = fake_episode()
    del arrays[S.CONTACT]
    with pytest.raises(InputError, match="'contact' is missing"):
        S.validate_episode(arrays, attrs)
    arrays, attrs = fake_episode()
    for name, value in [
        (S.ATTR_SEED, "x"),
        (S.ATTR_HAND_URDF_SHA256, "abc"),
        (S.ATTR_OCCLUDERS, "{not json"),
        (S.ATTR_SCHEMA_VERSION, S.SCHEMA_VERSION + 1),
        (S.ATTR_FPS, 0.0),
    ]:
        bad = {**attrs, name: value}
        with pytest.raises(InputError, match=repr(name)):
            S.validate_episode(arrays, bad)
    with pytest.raises(InputError, match="'seed' is missing"):
        S.validate_episode(arrays, {k: v for k, v in attrs.items() if k != S.ATTR_SEED})


def test_write_refuses_bad_episode_and_leaves_nothing(tmp_path, fake_episode):
    arrays, attrs = fake_episode()
    arrays[S.CONTACT] = arrays[S.CONTACT] + 5
    with pytest.raises(InputError, match="'contact'"):
        io.write_episode(tmp_path / "x.h5", arrays, attrs)
    assert list(tmp_path.iterdir()) == []


def test_interrupted_write_leaves_no_valid_looking_file(tmp_path, fake_episode, monkeypatch):
    arrays, attrs = fake_episode()
    calls = {"n": 0}
    real = h5py.Group.create_dataset

    def failing(self, name, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 5:
            raise KeyboardInterrupt  # as Ctrl-C in the middle of the file
        return real(self, name, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", failing)
    with pytest.raises(KeyboardInterrupt):
        io.write_episode(tmp_path / "ep.h5", arrays, attrs)
    assert list(tmp_path.iterdir()) == []  # neither the file nor its temporary


def test_killed_write_leaves_only_a_temp_file(tmp_path, fake_episode):
    """A SIGKILL mid-write: the destination never appears; the leftover is a temp file no reader lists."""
    import multiprocessing as mp

    arrays, attrs = fake_episode(T=4, H=200, W=200)
    ctx = mp.get_context("fork")
    proc = ctx.Process(target=_write_then_hang, args=(tmp_path / "ep.h5", arrays, attrs))
    proc.start()
    proc.join(30)
    assert proc.exitcode == -9
    names = [p.name for p in tmp_path.iterdir()]
    assert "ep.h5" not in names and len(names) == 1
    assert fileio.is_temp_file(tmp_path / names[0])
    assert io.list_episode_files(tmp_path) == []


def _write_then_hang(path, arrays, attrs):
    real = h5py.Group.create_dataset

    def killing(self, name, *args, **kwargs):
        if name == S.MASK:
            os.kill(os.getpid(), 9)
        return real(self, name, *args, **kwargs)

    h5py.Group.create_dataset = killing
    io.write_episode(path, arrays, attrs)


def test_truncated_or_garbage_file_is_input_error(tmp_path, fake_episode):
    arrays, attrs = fake_episode()
    path = tmp_path / "ep.h5"
    io.write_episode(path, arrays, attrs)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="ep.h5"):
        io.read_episode(path)
    (tmp_path / "junk.h5").write_text("hello")
    with pytest.raises(InputError, match="junk.h5"):
        io.EpisodeReader(tmp_path / "junk.h5")
    with pytest.raises(InputError, match="does not exist"):
        io.read_episode(tmp_path / "missing.h5")


def test_reader_is_lazy_and_matches(tmp_path, fake_episode):
    arrays, attrs = fake_episode(T=7)
    path = tmp_path / "ep.h5"
    io.write_episode(path, arrays, attrs)
    with io.EpisodeReader(path) as r:
        assert (len(r), r.height, r.width, r.n_joints) == (7, 12, 16, 16)
        assert r._lowdim is None  # nothing read yet
        fr = r[5]
        np.testing.assert_array_equal(fr[S.RGB], arrays[S.RGB][5])
        np.testing.assert_array_equal(fr[S.JOINT_POS], arrays[S.JOINT_POS][5])
        np.testing.assert_array_equal(r.image(S.DEPTH, -1), arrays[S.DEPTH][-1])
        np.testing.assert_array_equal(r.K, arrays[S.K])
        with pytest.raises(InputError, match="out of range"):
            r.frame(7)
    assert not r.file.id.valid
    assert io.verify_episode(path) == attrs


def test_verify_detects_bad_frame(tmp_path, fake_episode):
    arrays, attrs = fake_episode(T=4)
    path = tmp_path / "ep.h5"
    io.write_episode(path, arrays, attrs)
    with h5py.File(path, "r+") as f:
        f[S.MASK][2, 0, 0] = 7
    with pytest.raises(InputError, match="frame 2: array 'mask'"):
        io.verify_episode(path)


def test_manifest_counts_and_checksums(fake_dataset):
    m = io.check_manifest(fake_dataset)
    c = m["counts"]
    assert (c["episodes"], c["frames"]) == (5, 5 + 6 + 7 + 8 + 9)
    assert (c["clean_episodes"], c["occluded_episodes"]) == (3, 2)
    assert c["by_split"]["train"]["occluded_frames"] == 7
    assert m["seeds"] == {"train": [100, 101, 102], "val": [103], "test": [104]}
    assert m["generate_args"] == {"test": True}
    assert [e["file"] for e in m["episodes"]][:2] == ["train_00000.h5", "train_00001.h5"]
    # flip one byte of a file: the checksum catches it, naming the file
    p = fake_dataset / "val_00000.h5"
    data = bytearray(p.read_bytes())
    data[-100] ^= 0xFF
    p.write_bytes(bytes(data))
    with pytest.raises(InputError, match="val_00000.h5: sha256"):
        io.check_manifest(fake_dataset)


def test_manifest_detects_missing_and_unlisted(fake_dataset, fake_episode):
    arrays, attrs = fake_episode(seed=999)
    io.write_episode(fake_dataset / "train_00009.h5", arrays, attrs)
    with pytest.raises(InputError, match="train_00009.h5: episode file not listed"):
        io.check_manifest(fake_dataset)
    io.write_manifest(fake_dataset)  # rescan keeps generate_args
    m = io.check_manifest(fake_dataset)
    assert m["counts"]["episodes"] == 6 and m["generate_args"] == {"test": True}
    (fake_dataset / "train_00001.h5").unlink()
    with pytest.raises(InputError, match="train_00001.h5: listed in the manifest but missing"):
        io.check_manifest(fake_dataset)


def test_manifest_errors(tmp_path):
    with pytest.raises(InputError, match="no manifest"):
        io.read_manifest(tmp_path)
    (tmp_path / io.MANIFEST_NAME).write_text("[1, 2")
    with pytest.raises(InputError, match="unreadable manifest"):
        io.read_manifest(tmp_path)
    (tmp_path / io.MANIFEST_NAME).write_text(json.dumps({"format": "other"}))
    with pytest.raises(InputError, match="not a kinefuse dataset manifest"):
        io.read_manifest(tmp_path)
    io.write_manifest(tmp_path, records=[], complete=False)
    with pytest.raises(InputError, match="incomplete dataset"):
        io.check_manifest(tmp_path)
