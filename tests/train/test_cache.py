import numpy as np
import torch

from kinefuse.data.dataset import FrameDataset
from kinefuse.train.cache import CachedFrames, build_cache, cache_path, cache_problem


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
    # no temporary left behind: the only hidden entry is the builders' lock file
    assert [p.name for p in folder.parent.iterdir() if p.name.startswith(".")] == [f".{folder.name}.lock"]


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


def test_a_modified_cache_is_rebuilt_not_trained_on(tiny_data, tmp_path, capsys):
    """Issue 37: NaN written into the decompressed frame cache, or a cache without checksums (an older
    kinefuse's), is found on reuse by the sizes and sha256 in its index.json, discarded and rebuilt."""
    import json
    import shutil

    ds = tmp_path / "ds"
    shutil.copytree(tiny_data, ds, ignore=shutil.ignore_patterns(".cache"))
    frames = FrameDataset(ds, split="train")
    folder = build_cache(frames, ds, "train", progress=False)
    assert cache_problem(folder) is None
    good = np.load(folder / "depth.npy").copy()
    depth = np.load(folder / "depth.npy", mmap_mode="r+")
    depth[1, 10, 10] = np.nan
    depth.flush()
    del depth
    assert "depth.npy differs from its sha256" in cache_problem(folder)
    capsys.readouterr()
    assert build_cache(frames, ds, "train", progress=False) == folder
    err = capsys.readouterr().err.strip()
    assert (
        len(err.splitlines()) == 1
        and f"frame cache {folder}: depth.npy differs" in err
        and "rebuilding" in err
    )
    assert np.array_equal(np.load(folder / "depth.npy"), good) and cache_problem(folder) is None
    cached = CachedFrames(folder)
    assert np.all(np.isfinite(np.asarray(cached[1]["depth"], np.float32)))
    index = json.loads((folder / "index.json").read_text())
    del index["files"]  # a cache from before the checksums
    (folder / "index.json").write_text(json.dumps(index))
    assert "no checksums" in cache_problem(folder)
    build_cache(frames, ds, "train", progress=False)
    assert cache_problem(folder) is None
    (folder / "mask.npy").unlink()
    assert cache_problem(folder) == "mask.npy is missing"
    # nothing half deleted left (the builders' lock file stays)
    assert not [p for p in folder.parent.iterdir() if p.name.startswith(".") and p.is_dir()]


def test_a_killed_builders_leftovers_are_swept_and_builders_take_turns(tiny_data, tmp_path):
    """A builder killed mid-way leaves its temporary folder (a whole split's images); the next build removes
    it. Two builders at once (threads here, processes alike: a file lock) build the cache once."""
    import shutil
    import threading

    ds = tmp_path / "ds"
    shutil.copytree(tiny_data, ds, ignore=shutil.ignore_patterns(".cache"))
    frames = FrameDataset(ds, split="train")
    final = cache_path(ds, "train")
    stale = final.parent / f".{final.name}.killed123"
    stale.mkdir(parents=True)
    (stale / "rgb.npy").write_bytes(b"x" * 1000)
    results = []
    threads = [
        threading.Thread(target=lambda: results.append(build_cache(frames, ds, "train", progress=False)))
        for _ in range(2)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results == [final, final] and cache_problem(final) is None and not stale.exists()
    assert not [p for p in final.parent.iterdir() if p.name.startswith(".") and p.is_dir()]
