import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from kinefuse.cli.main import main
from kinefuse.errors import InputError
from kinefuse.hand import load_hand
from kinefuse.models import make_model
from kinefuse.models.checkpoint import MODEL_FILE, load_config
from kinefuse.objects import get_tool
from kinefuse.train.losses import LossConfig, SurfaceSDF, total_loss
from kinefuse.train.pairs import PairConfig, PairDataset, collate
from kinefuse.train.trainer import TrainConfig, surface_samples, train


def _cfg(data, out, **kw):
    base = dict(
        encoder="kinefuse",
        preset="smoke",
        data=str(data),
        out=str(out),
        steps=4,
        batch_size=4,
        workers=0,
        val_every=1000,
        val_frames=2,
        ckpt_every=2,
        warmup_steps=1,
        bf16=False,
    )
    return TrainConfig(**(base | kw))


@pytest.mark.slow
def test_the_refiner_overfits_one_fixed_batch(tiny_data):
    """The learning regression check: on one fixed batch of smoke-preset pairs, the predicted pose's ADD must
    fall by a large factor and the object focus must find the tool. A broken target, update convention,
    BatchNorm mode or mask label fails this long before a full training run would show it."""
    from kinefuse.data.dataset import FrameDataset
    from kinefuse.train.losses import add_loss

    torch.manual_seed(0)
    hand, tool = load_hand(), get_tool("pencil")
    model = make_model("vonly", "smoke", hand)
    pairs = PairDataset(
        FrameDataset(tiny_data), tool, hand, model.cfg.crop_px, 1.2, PairConfig(occlusion_max=0.0)
    )
    batch = collate([pairs[(i, i)] for i in range(8)])
    pts, normals = surface_samples(tool, 1000)
    geom = {
        "model_pts": torch.as_tensor(tool.model_points.copy()),
        "sdf": SurfaceSDF(pts, normals),
        "tip_radius": torch.full((4,), 0.012, dtype=torch.float64),
        "hand_pt_radius": torch.zeros(256),
    }

    def add_eval() -> float:  # in eval mode, as the refiner is used
        model.eval()
        with torch.no_grad():
            out = model(batch["A"], batch["B"], None, batch["T_hyp"])
        model.train()
        return add_loss(out["T_new"], batch["T_gt"], geom["model_pts"], 0.01).item()

    before = add_eval()
    opt = torch.optim.AdamW(model.parameters(), lr=2e-3)
    for _ in range(100):
        out = total_loss(model(batch["A"], batch["B"], None, batch["T_hyp"]), batch, geom, LossConfig())
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
    assert add_eval() < 0.2 * before
    assert out["mask_iou"].item() > 0.8


@pytest.mark.slow
def test_interrupted_and_resumed_run_matches_uninterrupted(tiny_data, tmp_path):
    straight = train(_cfg(tiny_data, tmp_path / "a"), progress=False)
    assert straight["finished"] and straight["steps"] == 4
    cut = train(_cfg(tiny_data, tmp_path / "b"), progress=False, max_steps_this_call=2)
    assert not cut["finished"]
    train(_cfg(tiny_data, tmp_path / "b"), resume=True, progress=False)
    a, b = load_file(tmp_path / "a" / MODEL_FILE), load_file(tmp_path / "b" / MODEL_FILE)
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    rows = [json.loads(r) for r in (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1, 2, 3, 4]
    cfg = load_config(tmp_path / "a")
    assert cfg["data_manifest_sha256"] and cfg["git_revision"] and cfg["model"]["encoder"] == "kinefuse"


@pytest.mark.slow
def test_stage_two_loads_both_stages_and_freezes_the_backbone(tiny_data, tmp_path):
    train(_cfg(tiny_data, tmp_path / "v", encoder="vonly", steps=2), progress=False)
    train(_cfg(tiny_data, tmp_path / "h", stage="haptic", steps=2), progress=False)
    ft = _cfg(
        tiny_data,
        tmp_path / "f",
        steps=2,
        init=str(tmp_path / "v"),
        haptic_init=str(tmp_path / "h"),
        frozen_epochs=100.0,
    )
    train(ft, progress=False)
    v, h, f = (load_file(tmp_path / d / MODEL_FILE) for d in ("v", "h", "f"))
    visual = [k for k in f if k.startswith("visual.")]
    assert visual and all(torch.equal(f[k], v[k]) for k in visual)  # frozen for the whole (short) run
    assert any(not torch.equal(f[k], v[k]) for k in f if k.startswith("trans_head."))
    assert load_config(tmp_path / "f")["loaded"]["haptic_init"] > 0
    hap = [k for k in f if k.startswith(("haptic.", "normalizer."))]
    assert "normalizer.mean" in hap and all(
        torch.equal(f[k], h[k]) for k in hap if k.startswith("normalizer.")
    )


def test_bad_arguments_are_one_line_errors(tiny_data, tmp_path, capsys):
    with pytest.raises(InputError, match="exactly one"):
        TrainConfig(encoder="vonly", preset="smoke", data=".", out=".")
    with pytest.raises(InputError, match="needs --init"):
        _cfg(tiny_data, tmp_path, stage="finetune")
    rc = main(
        [
            "train",
            "--encoder",
            "nope",
            "--preset",
            "smoke",
            "--data",
            str(tiny_data),
            "--out",
            str(tmp_path / "r"),
            "--steps",
            "1",
        ]
    )
    assert rc == 2 and "unknown encoder" in capsys.readouterr().err
    rc = main(
        [
            "train",
            "--encoder",
            "vonly",
            "--preset",
            "smoke",
            "--data",
            str(tmp_path / "none"),
            "--out",
            str(tmp_path / "r"),
            "--steps",
            "1",
        ]
    )
    assert rc == 2


@pytest.mark.slow
def test_touch_stage_one_is_validated_and_gives_stage_two_its_encoder(tiny_data, tmp_path):
    """A touch refiner's stage 1 predicts the hypothesis correction and is scored on held-out frames (its
    metrics carry the validation ADD before and after); stage 2 with the split readout loads its encoder."""
    h = _cfg(tiny_data, tmp_path / "h", stage="haptic", steps=2, touch=True, val_every=2, val_frames=3)
    train(h, progress=False)
    rows = [json.loads(r) for r in (tmp_path / "h" / "metrics.jsonl").read_text().splitlines()]
    assert rows[-1]["val_add_cm_unrefined"] > 0 and np.isfinite(rows[-1]["val_add_cm"])
    train(_cfg(tiny_data, tmp_path / "v", encoder="vonly", steps=2), progress=False)
    ft = _cfg(
        tiny_data,
        tmp_path / "f",
        steps=2,
        init=str(tmp_path / "v"),
        haptic_init=str(tmp_path / "h"),
        touch=True,
        readout="split",
    )
    train(ft, progress=False)
    f, hs = (load_file(tmp_path / d / MODEL_FILE) for d in ("f", "h"))
    assert "trans_out_h.weight" in f and load_config(tmp_path / "f")["model"]["readout"] == "split"
    assert torch.equal(f["normalizer.mean"], hs["normalizer.mean"])
    with pytest.raises(InputError, match="--readout split: V-only"):
        _cfg(tiny_data, tmp_path / "x", encoder="vonly", readout="split")
