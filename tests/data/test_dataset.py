"""FrameDataset: length, indexing, splits, lazy opening, worker processes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kinefuse import schema as S
from kinefuse.data import io
from kinefuse.data.dataset import FrameDataset
from kinefuse.data.haptics import haptic_tensors
from kinefuse.errors import InputError


def test_length_indexing_and_splits(fake_dataset):
    train = FrameDataset(fake_dataset, split="train")
    assert len(train) == 5 + 6 + 7
    assert [e["file"] for e in train.episodes] == ["train_00000.h5", "train_00001.h5", "train_00002.h5"]
    assert len(FrameDataset(fake_dataset, split="val")) == 8
    assert len(FrameDataset(fake_dataset, split="test")) == 9
    assert len(FrameDataset(fake_dataset, split=None)) == 35
    assert train.locate(0) == (0, 0) and train.locate(4) == (0, 4) and train.locate(5) == (1, 0)
    assert train.locate(-1) == (2, 6)
    with pytest.raises(IndexError):
        train.locate(18)
    # train seeds and test seeds never overlap
    test = FrameDataset(fake_dataset, split="test")
    assert not {e["seed"] for e in train.episodes} & {e["seed"] for e in test.episodes}


def test_item_contents_match_file(fake_dataset):
    ds = FrameDataset(fake_dataset, split="train")
    item = ds[5 + 3]  # episode 1, frame 3
    arrays, attrs = io.read_episode(fake_dataset / "train_00001.h5")
    assert item["episode"] == "train_00001" and item["frame"] == 3 and item["episode_index"] == 1
    assert item["object"] == "pencil"
    assert item["rgb"].dtype == torch.uint8 and item["rgb"].shape == (12, 16, 3)
    np.testing.assert_array_equal(item["rgb"].numpy(), arrays[S.RGB][3])
    np.testing.assert_array_equal(item["depth"].numpy(), arrays[S.DEPTH][3])
    np.testing.assert_array_equal(item["mask"].numpy(), arrays[S.MASK][3])
    np.testing.assert_allclose(item["T_cam_obj"].numpy(), arrays[S.T_CAM_OBJ][3], rtol=1e-6)
    np.testing.assert_array_equal(item["haptics"].numpy(), haptic_tensors(arrays)[3])
    assert item["haptics"].shape == (16, 4, 7) and item["K"].dtype == torch.float32


def test_lazy_opening_and_bounded_handles(fake_dataset):
    ds = FrameDataset(fake_dataset, split=None, max_open_files=2)
    assert len(ds._readers) == 0  # building the index opens nothing
    for i in range(len(ds)):
        ds[i]
        assert len(ds._readers) <= 2
    ds.close()
    assert len(ds._readers) == 0


@pytest.mark.slow
def test_dataloader_workers(fake_dataset):
    ds = FrameDataset(fake_dataset, split="train")
    ds[0]  # the parent holds an open file; workers must open their own
    loader = torch.utils.data.DataLoader(ds, batch_size=4, num_workers=2, shuffle=False)
    batches = list(loader)
    assert sum(len(b["frame"]) for b in batches) == len(ds)
    assert batches[0]["haptics"].shape == (4, 16, 4, 7)
    np.testing.assert_array_equal(batches[0]["rgb"][1].numpy(), ds[1]["rgb"].numpy())


def test_files_and_errors(fake_dataset, tmp_path):
    files = sorted(fake_dataset.glob("*.h5"))
    assert len(FrameDataset(files, split="test")) == 9
    with pytest.raises(InputError, match="split"):
        FrameDataset(fake_dataset, split="training")
    with pytest.raises(InputError, match="no such dataset"):
        FrameDataset(tmp_path / "nope")
    with pytest.raises(InputError, match="no manifest"):
        FrameDataset(tmp_path)
    (fake_dataset / "val_00000.h5").write_bytes(b"x")
    with pytest.raises(InputError, match="val_00000.h5"):
        FrameDataset(fake_dataset, split="val", verify=True)
