"""Issue 15, item 4: a refiner trained on a family of tools, used on a tool it never saw. Each training pair
renders its hypothesis crop with its own episode's tool and the losses use that tool's points and surface;
the run records every training tool; evaluate takes a tool outside them and says it is unseen; a run of one
tool still refuses another without --any-tool."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from kinefuse.cli.main import main
from kinefuse.errors import InputError
from kinefuse.objects import get_tool

FAMILY = ("pencil", "variant:3")
UNSEEN = "variant:5"
SIZE = dict(width=96, height=72)


@pytest.fixture(scope="module")
def family_data(tmp_path_factory):
    """2 training and 2 validation episodes of 6 frames, the pencil and variant:3 in turn."""
    from kinefuse.data.generate import generate

    out = tmp_path_factory.mktemp("family") / "ds"
    generate(out, episodes=2, frames=6, val_episodes=2, seed=4, objects=FAMILY, progress=False, **SIZE)
    return out


@pytest.fixture(scope="module")
def unseen_data(tmp_path_factory):
    """A dataset of a third tool: 1 training and 1 test episode of 4 frames of variant:5."""
    from kinefuse.data.generate import generate

    out = tmp_path_factory.mktemp("unseen") / "ds"
    generate(out, episodes=1, frames=4, test_episodes=1, seed=6, objects=(UNSEEN,), progress=False, **SIZE)
    return out


@pytest.fixture(scope="module")
def family_run(family_data):
    """A smoke run of 3 steps on the family, recording which tool rendered each training pair's crop A."""
    import kinefuse.models.crops as crops
    from kinefuse.train.trainer import TrainConfig, train

    rendered: list[str] = []
    real = crops.make_crops

    def spy(rgb, depth, K, T_hyp, tool, crop_px, **kw):
        if kw.get("offset_uv") is not None:  # a training pair (validation renders whole frames)
            rendered.append(tool.name)
        return real(rgb, depth, K, T_hyp, tool, crop_px, **kw)

    out = family_data.parent / "run"
    cfg = TrainConfig(
        encoder="kinefuse",
        preset="smoke",
        data=str(family_data),
        out=str(out),
        steps=3,
        batch_size=4,
        workers=0,
        val_every=3,
        val_frames=4,
        bf16=False,
    )
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(crops, "make_crops", spy)
        summary = train(cfg, progress=False)
    return out, summary, rendered


@pytest.mark.slow
def test_each_pair_renders_and_scores_its_own_tool(family_data):
    from kinefuse.data.dataset import FrameDataset
    from kinefuse.data.io import dataset_hand
    from kinefuse.models.crops import crop_windows
    from kinefuse.models.render import get_renderer
    from kinefuse.train.losses import batch_geometry
    from kinefuse.train.pairs import PairConfig, PairDataset, collate
    from kinefuse.train.trainer import _loss_geometry, _tool_names, frame_tool_index

    frames = FrameDataset(family_data, split="train")
    names = _tool_names(frames)
    assert names == sorted(FAMILY)
    tools = [get_tool(n) for n in names]
    ft = frame_tool_index(frames, names)
    assert list(ft) == [names.index(frames[i]["object"]) for i in range(len(frames))]
    assert set(ft) == {0, 1}
    hand, cfg = dataset_hand(family_data), PairConfig(occlusion_max=0.0)
    multi = PairDataset(frames, tools, hand, 32, 1.2, cfg, frame_tool=ft)
    single = [PairDataset(frames, t, hand, 32, 1.2, cfg) for t in tools]
    idx = [0, len(frames) - 1]  # the first frame is the first episode's, the last the second's: two tools
    for i in idx:
        item, k = multi[(i, 11)], int(ft[i])
        assert int(item["tool_index"]) == k
        assert torch.equal(item["A"], single[k][(i, 11)]["A"])  # rendered with its own tool, nothing else
        assert not torch.equal(item["A"], single[1 - k][(i, 11)]["A"])
    # the two tools at the same pose in the same window: different silhouettes
    fr = frames[0]
    T = fr["T_cam_obj"].double().numpy()
    _, _, _, K_crop = crop_windows(fr["K"].double().numpy(), T, tools[0].diameter, 32)
    sil = [get_renderer(t, 32).render(K_crop, T)[1][0] > 0 for t in tools]
    iou = (sil[0] & sil[1]).sum() / (sil[0] | sil[1]).sum()
    assert sil[0].sum() > 20 and sil[1].sum() > 20 and iou < 0.7, iou
    # the losses take each pair's tool's model points and surface
    geom = _loss_geometry(tools, hand, torch.device("cpu"))
    batch = collate([multi[(i, i)] for i in idx])
    pts, sdf = batch_geometry(geom, batch)
    p = torch.randn(len(idx), 5, 3, dtype=torch.float64) * 0.01
    sd = sdf(p)
    for row, i in enumerate(idx):
        own = _loss_geometry(tools[int(ft[i])], hand, torch.device("cpu"))
        assert torch.equal(pts[row], own["model_pts"])
        assert torch.allclose(sd[row], own["sdf"](p[row]))


@pytest.mark.slow
def test_a_family_run_records_every_tool(family_run):
    run, summary, rendered = family_run
    config = json.loads((run / "config.json").read_text())
    assert [r["signature"]["name"] for r in config["tools"]] == sorted(FAMILY)
    assert config["tools"][1]["source"] == {"builtin": "variant:3"}
    assert config["tool"] == config["tools"][0]["signature"]["name"]
    assert set(rendered) == set(FAMILY) and len(rendered) == 3 * 4  # 3 steps of 4 pairs, both tools
    assert np.isfinite(summary["best_val_add_cm"]) and np.isfinite(summary["last"]["loss"])


@pytest.mark.slow
def test_a_family_run_evaluates_on_an_unseen_tool(family_run, unseen_data, tiny_data, capsys):
    run = family_run[0]
    argv = ["evaluate", "--run", str(run), "--json", "--occlusion", "0"]
    capsys.readouterr()
    assert main([*argv, "--data", str(unseen_data), "--mode", "perframe", "--frames", "2"]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert out["tool"] == UNSEEN and out["tool_seen"] is False
    assert out["trained_tools"] == sorted(FAMILY)
    assert f"tool evaluated: {UNSEEN} (unseen" in cap.err
    assert np.isfinite(out["results"]["0.0"]["add_cm"])
    assert main([*argv, "--data", str(unseen_data), "--mode", "sequential"]) == 0
    assert json.loads(capsys.readouterr().out)["tool_seen"] is False
    # a tool of the family (tiny_data is the pencil): seen
    assert main([*argv, "--data", str(tiny_data), "--mode", "perframe", "--frames", "1"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["tool_seen"] is True and "tool evaluated: pencil (seen in training" in cap.err


@pytest.mark.slow
def test_the_tracker_of_a_family_run_needs_the_tool_named(family_run):
    from kinefuse.track import Tracker

    K = np.array([[60.0, 0, 48], [0, 60.0, 36], [0, 0, 1]])
    with pytest.raises(InputError, match=r"trained on 2 tools \(pencil, variant:3\); name the tool"):
        Tracker.from_run(family_run[0], K=K)
    assert Tracker.from_run(family_run[0], K=K, tool=UNSEEN).tool is get_tool(UNSEEN)


@pytest.mark.slow
def test_a_one_tool_run_refuses_another_tool_without_any_tool(tiny_run, unseen_data, capsys):
    argv = ["evaluate", "--run", str(tiny_run), "--data", str(unseen_data), "--mode", "perframe"]
    argv += ["--frames", "1", "--occlusion", "0", "--json"]
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert f"tool '{UNSEEN}' is not the tool the model was trained on ('pencil')" in err
    assert "--any-tool" in err
    assert main([*argv, "--any-tool"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["tool_seen"] is False and f"tool evaluated: {UNSEEN} (unseen" in cap.err


def test_the_documented_family_commands_parse(doc_commands):
    """docs/training.md, "Training on a family of tools": generate, train, generate, evaluate, as written."""
    import shlex

    from kinefuse.cli.main import build_parser

    text = " ".join(doc_commands("training.md", "Training on a family of tools")).replace("\\ ", "")
    commands = [c.strip() for c in text.split("kinefuse ") if c.strip()]
    assert [shlex.split(c)[0] for c in commands] == ["generate", "train", "generate", "evaluate"]
    for c in commands:
        build_parser().parse_args(shlex.split(c))
    objects = shlex.split(commands[0])[shlex.split(commands[0]).index("--objects") + 1].split(",")
    assert any(o.startswith("variant:") for o in objects) and "marker" not in objects  # the unseen tool
