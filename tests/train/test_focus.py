"""The shipped refiners' object focus finds the tool on frames no model has seen."""

import numpy as np
import pytest
import torch

from kinefuse.data.dataset import FrameDataset
from kinefuse.hand import load_hand
from kinefuse.models.checkpoint import load_run
from kinefuse.objects import get_tool
from kinefuse.track.pretrained import pretrained
from kinefuse.train.losses import mask_iou
from kinefuse.train.pairs import PairConfig, PairDataset, collate


@pytest.fixture(scope="module")
def held_out(tmp_path_factory):
    """Four full-size frames of an episode from a dataset seed no shipped model was trained on."""
    from kinefuse.data.generate import generate

    out = tmp_path_factory.mktemp("held_out") / "ds"
    generate(out, episodes=1, frames=4, seed=987_654, progress=False)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["vonly-cpu", "kinefuse-cpu"])
def test_shipped_focus_segments_held_out_frames_well_above_chance(held_out, name):
    model, _ = load_run(pretrained(name))
    assert model.cfg.focus == "seg"
    tool, hand = get_tool("pencil"), load_hand()
    pairs = PairDataset(
        FrameDataset(held_out),
        tool,
        hand,
        model.cfg.crop_px,
        model.cfg.crop_ratio,
        PairConfig(occlusion_max=0.0),
    )
    batch = collate([pairs[(i, 100 + i)] for i in range(len(pairs))])
    assert float(batch["mask"].sum()) > 0
    haptics = batch["haptics"] if model.uses_haptics else None
    with torch.no_grad():
        logits = model(batch["A"], batch["B"], haptics, batch["T_hyp"])["mask_logits"]
    iou = float(mask_iou(logits, batch["mask"]))
    # chance: calling every pixel "tool" scores the tool's share of the crop (a few percent)
    chance = float(np.mean([float(m.mean()) for m in batch["mask"]]))
    assert iou > 0.5 and iou > 5 * chance, (iou, chance)


@pytest.mark.slow
def test_hidden_pairs_cover_the_whole_tool_and_the_default_draws_the_same_pairs(held_out):
    """`hidden_share`: those pairs show none of the tool (its focus label is empty, the observed crop has no
    depth where the tool was); hidden_share 0 leaves every other pair exactly as it was."""
    tool, hand, frames = get_tool("pencil"), load_hand(), FrameDataset(held_out)

    def batch(cfg):
        pairs = PairDataset(frames, tool, hand, 64, 1.2, cfg)
        return collate([pairs[(i, 200 + i)] for i in range(len(pairs))])

    seen, same = batch(PairConfig()), batch(PairConfig(hidden_share=0.0))
    hidden = batch(PairConfig(hidden_share=1.0))
    assert all(torch.equal(seen[k], same[k]) for k in seen)
    assert float(seen["mask"].sum()) > 0 and float(hidden["mask"].sum()) == 0
    assert not torch.equal(hidden["B"], seen["B"])
    with pytest.raises(ValueError, match="hidden_share"):
        PairConfig(hidden_share=1.5)
