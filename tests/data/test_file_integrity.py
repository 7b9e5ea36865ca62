"""Issue 37: an episode file checks itself without a manifest (file format 2: a Fletcher32 checksum on every
dataset, the attributes' sha256), a file without them (format 1) still loads, unverified, and a damaged
file is always an InputError naming it, never an h5py exception."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from kinefuse import schema as S
from kinefuse.data import io
from kinefuse.errors import InputError


def _outcome(path, ref_arrays, ref_attrs) -> str:
    try:
        arrays, attrs = io.read_episode(path)
    except InputError as exc:
        assert str(path) in str(exc) and "\n" not in str(exc)
        return "refused"
    same = attrs == ref_attrs and all(np.array_equal(arrays[k], ref_arrays[k]) for k in S.ARRAY_SPECS)
    return "same" if same else "changed"


def _flips(path, tmp_path, n: int, limit: int | None = None, seed: int = 37):
    """Copies of `path` with one random bit flipped each (seeded), as (copy, offset)."""
    data = path.read_bytes()
    rng = np.random.default_rng(seed)
    for k in range(n):
        pos = int(rng.integers(min(limit or len(data), len(data))))
        b = bytearray(data)
        b[pos] ^= 1 << int(rng.integers(8))
        p = tmp_path / f"flip{k}.h5"
        p.write_bytes(bytes(b))
        yield p, pos


def test_written_files_carry_a_checksum_on_every_dataset(tmp_path, fake_episode):
    arrays, attrs = fake_episode(T=4)
    path = tmp_path / "ep.h5"
    io.write_episode(path, arrays, attrs)
    with h5py.File(path, "r") as f:
        assert all(f[k].fletcher32 for k in S.ARRAY_SPECS)
        assert f.attrs[io.ATTR_FILE_FORMAT] == io.FILE_FORMAT == 2
        assert f.attrs[io.ATTR_ATTRS_SHA256] == io.attrs_digest(dict(f.attrs))
    with io.EpisodeReader(path) as r:
        assert (
            r.file_format == 2 and r.attrs == attrs
        )  # the integrity attributes are the file's, not the episode's
    back, back_attrs = io.read_episode(path)
    assert back_attrs == attrs and io.verify_episode(path) == attrs


@pytest.mark.slow
def test_single_bit_flips_of_a_lone_file_are_refused(tmp_path, fake_episode):
    """150 seeded single-bit flips anywhere in a standalone file (no manifest): each is refused with an
    InputError naming the file, or changes nothing that is read (unused bytes)."""
    arrays, attrs = fake_episode(T=3)
    path = tmp_path / "lone.h5"
    io.write_episode(path, arrays, attrs)
    ref, ref_attrs = io.read_episode(path)
    seen = {"refused": 0, "same": 0, "changed": 0}
    for p, pos in _flips(path, tmp_path, 150):
        outcome = _outcome(p, ref, ref_attrs)
        assert outcome != "changed", f"a flip at byte {pos} was read as different data"
        seen[outcome] += 1
    assert seen["refused"] > 100


@pytest.mark.slow
def test_metadata_flips_of_an_old_file_are_input_errors(tmp_path, fake_episode, write_format1):
    """A format-1 file (no checksums) with bits flipped in its HDF5 metadata: an InputError naming the file
    or a read, never h5py's RuntimeError / KeyError ("Unable to synchronously check link existence")."""
    arrays, attrs = fake_episode(T=3)
    path = tmp_path / "old.h5"
    write_format1(path, arrays, attrs)
    for p, _ in _flips(path, tmp_path, 100, limit=4096, seed=1):
        _outcome(p, arrays, attrs)  # raises anything but InputError
        with _maybe_refused():  # an InputError, or it reads
            with io.EpisodeReader(p) as r:
                r.frame(0)


class _maybe_refused:
    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        return kind is None or issubclass(kind, InputError)


def test_a_format1_file_still_loads_unverified(tmp_path, fake_episode, write_format1):
    arrays, attrs = fake_episode(T=4)
    path = tmp_path / "old.h5"
    write_format1(path, arrays, attrs)
    back, back_attrs = io.read_episode(path)
    assert back_attrs == attrs and np.array_equal(back[S.DEPTH], arrays[S.DEPTH])
    with io.EpisodeReader(path) as r:
        assert r.file_format == 1
    io.reseal_attributes(path)  # a format-1 file is left as it is
    with h5py.File(path, "r") as f:
        assert io.ATTR_ATTRS_SHA256 not in f.attrs


def test_an_edited_attribute_is_refused_until_resealed(tmp_path, fake_episode):
    arrays, attrs = fake_episode(T=4)
    path = tmp_path / "ep.h5"
    io.write_episode(path, arrays, attrs)
    with h5py.File(path, "r+") as f:
        f.attrs[S.ATTR_SEED] = 12345
    with pytest.raises(InputError, match=r"ep.h5: attributes differ from their checksum"):
        io.read_episode(path)
    io.reseal_attributes(path)
    assert io.read_episode(path)[1][S.ATTR_SEED] == 12345
    with h5py.File(path, "r+") as f:
        del f.attrs[io.ATTR_ATTRS_SHA256]
    with pytest.raises(InputError, match="damaged integrity attributes"):
        io.EpisodeReader(path)
    with h5py.File(path, "r+") as f:
        f.attrs[io.ATTR_FILE_FORMAT] = 3
    with pytest.raises(InputError, match="file format 3, this kinefuse reads formats 1-2"):
        io.EpisodeReader(path)


def test_a_dataset_that_lost_its_checksum_is_refused(tmp_path, fake_episode):
    arrays, attrs = fake_episode(T=2)
    path = tmp_path / "ep.h5"
    io.write_episode(path, arrays, attrs)
    with h5py.File(path, "r+") as f:  # replaced by one without a checksum
        a = f[S.TIMESTAMPS][()]
        del f[S.TIMESTAMPS]
        f.create_dataset(S.TIMESTAMPS, data=a)
    with pytest.raises(InputError, match="array 'timestamps' has no checksum"):
        io.read_episode(path)
