"""Adding an encoder is one module and one registry line: a throwaway encoder, registered here, goes through
`kinefuse experiment` end to end (data, both training stages, evaluations, attention, report)."""

import json
from dataclasses import replace

import pytest
from torch import nn

from kinefuse.cli.main import main
from kinefuse.config import EXPERIMENT_PRESETS
from kinefuse.models.haptic.tokenizer import HapticEncoder
from kinefuse.models.registry import encoder_names, register_encoder, unregister_encoder


# ---- the "one module" ---------------------------------------------------------------------------------
class MeanPoolEncoder(HapticEncoder):
    """B,J,TAU,C -> B,1,D: the mean of the joint tokens."""

    def __init__(self, cfg) -> None:
        super().__init__(cfg)
        self.n_tokens = 1
        self.norm = nn.LayerNorm(cfg.dim)

    def forward(self, h):
        return self.norm(self.tokenizer(h).mean(dim=1, keepdim=True))


@pytest.fixture
def meanpool():
    register_encoder("meanpool", "MeanPool", MeanPoolEncoder)  # ---- the "one registry line"
    yield "meanpool"
    unregister_encoder("meanpool")


@pytest.mark.slow
def test_a_registered_encoder_runs_the_smoke_experiment(meanpool, tmp_path, monkeypatch):
    # The smoke preset with shorter stages and two occlusion ratios, to keep the suite fast; same pipeline.
    smoke = EXPERIMENT_PRESETS["smoke"]
    quick = replace(smoke, pretrain_epochs=1, haptic_epochs=1, finetune_epochs=1, ratios=(0.0, 0.5))
    monkeypatch.setitem(EXPERIMENT_PRESETS, "smoke", quick)
    out = tmp_path / "exp"
    argv = ["experiment", "--preset", "smoke", "--out", str(out), "--seeds", "1", "--encoders", meanpool]
    assert main(argv) == 0
    saved = json.loads((out / "report.json").read_text())
    assert saved["encoders"] == ["vonly", "meanpool"]
    res = saved["results"]
    for mode in ("sequential", "perframe"):
        assert set(res[mode]) == {"vonly", "meanpool"}
        assert {"0.0", "0.5"} <= set(res[mode]["meanpool"])
    assert set(res["attention"]) == {"meanpool"}
    assert (out / "meanpool-s0" / "run" / "model.safetensors").is_file()
    md = (out / "report.md").read_text()
    assert "| MeanPool |" in md and "meanpool" not in md.replace("meanpool-s0", "")


def test_unregistering_forgets_the_encoder(meanpool):
    assert meanpool in encoder_names()
    unregister_encoder(meanpool)
    assert meanpool not in encoder_names()
    with pytest.raises(ValueError, match="built in"):
        unregister_encoder("kinefuse")
