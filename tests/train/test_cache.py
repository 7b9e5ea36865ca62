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
        for k in ("K", "T_cam_obj", "T_cam_palm", "haptics", "joint_pos"):
            assert torch.equal(a[k].to(b[k].dtype), b[k]), k
        for k in ("rgb", "mask"):
            assert np.array_equal(a[k].numpy(), b[k]), k
        assert np.allclose(
            a["depth"], b["depth"].astype(np.float32), rtol=6e-4, atol=0
        )  # float16: 0.05 % steps
    assert build_cache(frames, tiny_data, "train", progress=False) == folder  # reused, not rebuilt
    assert not [p for p in folder.parent.iterdir() if p.name.startswith(".")]  # no temporary left behind


def test_crops_from_a_sub_image_equal_crops_from_the_full_image(tiny_data):
    from kinefuse.geometry.se3 import perturb_pose
    from kinefuse.models.crops import make_crops
    from kinefuse.objects import get_tool

    fr = FrameDataset(tiny_data, split="train")[3]
    rgb, depth, K = fr["rgb"].numpy(), fr["depth"].numpy(), fr["K"].numpy().astype(np.float64)
    T = perturb_pose(
        fr["T_cam_obj"].double()[None], (5.0, 5.0), (0.005, 0.005), torch.Generator().manual_seed(0)
    )
    tool = get_tool("pencil")
    full = make_crops(rgb, depth, K, T, tool, 32)
    u0, v0 = 7, 5
    sub = make_crops(rgb[v0:, u0:], depth[v0:, u0:], K, T, tool, 32, offset_uv=(u0, v0))
    for a, b in zip(full, sub, strict=True):
        assert torch.equal(a, b)
