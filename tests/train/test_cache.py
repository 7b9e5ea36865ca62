import numpy as np
import torch

from kinefuse.data.dataset import FrameDataset
from kinefuse.train.cache import CachedFrames, build_cache, cache_path


def test_cache_matches_the_episode_files(tiny_data):
    frames = FrameDataset(tiny_data, split="train")
    folder = build_cache(frames, tiny_data, "train", progress=False)
    assert folder == cache_path(tiny_data, "train") and (folder / "index.json").is_file()
    cached = CachedFrames(folder)
    assert len(cached) == len(frames)
    for i in (0, len(frames) - 1):
        a, b = frames[i], cached[i]
        for k in ("rgb", "mask", "K", "T_cam_obj", "T_cam_palm", "haptics", "joint_pos"):
            assert torch.equal(a[k].to(b[k].dtype), b[k]), k
        assert np.allclose(a["depth"], b["depth"], rtol=6e-4, atol=0)  # float16: 0.05 % steps
    assert build_cache(frames, tiny_data, "train", progress=False) == folder  # reused, not rebuilt
    assert not [p for p in folder.parent.iterdir() if p.name.startswith(".")]  # no temporary left behind
