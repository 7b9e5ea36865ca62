import json

import numpy as np
import pytest

from kinefuse.cli.main import main
from kinefuse.data.dataset import FrameDataset
from kinefuse.errors import InputError
from kinefuse.eval import evaluate as ev
from kinefuse.objects import get_tool


def test_occlusion_reaches_the_model_and_is_identical_across_models(tiny_data, monkeypatch):
    seen = []

    def spy_step(model, tool, zero_modalities=(), bf16=False):
        def step(frame, T_hyp):
            seen.append(frame["depth"].copy())
            return frame["T_cam_obj"]  # an oracle

        return step

    monkeypatch.setattr(ev, "_step_fn", spy_step)
    frames = FrameDataset(tiny_data, split="test")
    tool = get_tool("pencil")
    res = ev.sequential(None, frames.episodes, tool, ratios=(0.0, 0.5))
    assert res["0.0"]["pos_cm"] == 0 and res["0.5"]["adds_auc"] == 100.0
    clean, occluded = seen[:8], seen[8:]
    assert all((o == 0).sum() > (c == 0).sum() for c, o in zip(clean, occluded, strict=True))
    seen.clear()
    ev.sequential(None, frames.episodes, tool, ratios=(0.5,))
    assert all(np.array_equal(a, b) for a, b in zip(seen, occluded, strict=True))
    pf = ev.perframe(None, frames, tool, ratios=(0.0,), n_frames=3)
    assert pf["0.0"]["n"] == 3 and pf["0.0"]["add_cm"] == 0


def test_evaluate_cli_on_a_trained_run(tiny_data, tiny_run, capsys):
    rc = main(
        [
            "evaluate",
            "--run",
            str(tiny_run),
            "--data",
            str(tiny_data),
            "--mode",
            "perframe",
            "--occlusion",
            "0,0.5",
            "--frames",
            "2",
            "--json",
        ]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["results"]) == {"hypothesis", "0.0", "0.5"} and out["encoder"] == "kinefuse"
    assert out["results"]["hypothesis"]["add_cm"] > 0  # unrefined hypotheses are perturbed by 2-10 mm
    assert all(np.isfinite(v["add_cm"]) for v in out["results"].values())


def test_bad_evaluate_input(tiny_data, tmp_path, capsys):
    assert main(["evaluate", "--run", str(tmp_path), "--data", str(tiny_data), "--mode", "perframe"]) == 2
    assert "not a run folder" in capsys.readouterr().err
    with pytest.raises(InputError, match="ratios"):
        from kinefuse.cli.evaluate import _ratios

        _ratios("0,1.5")


def test_components_separate_the_rotation_and_translation_of_one_refinement(tiny_data, tiny_run, capsys):
    model, config = ev.load_run(tiny_run)
    tool = get_tool(config["tool"])
    res = ev.perframe_components(model, FrameDataset(tiny_data, split="val"), tool, n_frames=3)
    assert set(res) == {
        "hypothesis",
        "refined",
        "rotation_inverted",
        "rotation_object_frame",
        "translation_only",
    }
    # translation-only keeps the hypothesis rotation and takes the refined translation
    assert res["translation_only"]["ang_deg"] == pytest.approx(res["hypothesis"]["ang_deg"])
    assert res["translation_only"]["pos_cm"] == pytest.approx(res["refined"]["pos_cm"])
    for k in ("rotation_inverted", "rotation_object_frame"):
        assert res[k]["pos_cm"] == pytest.approx(res["refined"]["pos_cm"])
    rc = main(
        [
            "evaluate",
            "--run",
            str(tiny_run),
            "--data",
            str(tiny_data),
            "--mode",
            "components",
            "--split",
            "val",
            "--frames",
            "2",
            "--json",
        ]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["mode"] == "components" and "translation_only" in out["results"]
