"""The smoke experiment end to end: every stage, the report's schema, and the stage cache on a second run."""

import json

import pytest

from kinefuse.cli.main import main
from kinefuse.experiment.pipeline import run_experiment


@pytest.fixture(scope="module")
def smoke_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("exp") / "smoke"
    report = run_experiment("smoke", out, seeds=1, encoders=("kinefuse",), progress=False)
    return out, report


@pytest.mark.slow
def test_report_schema(smoke_report):
    out, report = smoke_report
    saved = json.loads((out / "report.json").read_text())
    assert saved["encoders"] == ["vonly", "kinefuse"] and saved["seeds"] == [0]
    res = saved["results"]
    ratios = {"0.0", "0.1", "0.3", "0.5", "0.7", "0.9"}
    assert set(res["sequential"]["kinefuse"]) == ratios
    assert set(res["perframe"]["kinefuse"]) == ratios | {"hypothesis"}  # plus the unrefined hypotheses
    for mode in ("sequential", "perframe"):
        assert set(res[mode]) == {"vonly", "kinefuse"}
        for cell in res[mode]["kinefuse"]["0.3"].values():
            assert set(cell) == {"mean", "std", "n"}
    assert set(res["ablation"]) == {"full", "zero_all", "proprio_only", "proprio_ft", "proprio_contact"}
    shares = res["attention"]["kinefuse"]["0.5"]
    for head in ("trans", "rot"):
        assert all(abs(sum(h) - 1.0) < 1e-3 for h in shares[head])
    for p in ("plots/drift.png", "plots/error_vs_occlusion.png", "plots/qualitative.png"):
        assert (out / p).stat().st_size > 1000
    md = (out / "report.md").read_text()
    assert "Table I" in md and "KineFuse" in md and "Best-to-worst" in md and "wall (s)" in md
    assert "(unrefined hypotheses)" in md
    # roll is unobservable for a thin tool: the long axis and its divergence stand beside the geodesic angle
    assert "Long axis (deg)" in md and "diverged, long axis (share)" in md
    assert set(res["ablation"]["full"]["0.5"]) == {"pos_cm", "ang_deg", "axis_deg", "add_cm"}
    # the paper's findings, each with a verdict by its fixed rule (Table II's only with manipulation)
    verdicts = {f["finding"]: f["verdict"] for f in res["findings"]}
    assert len(verdicts) == 6 and set(verdicts.values()) <= {"supported", "partly", "not", "untested"}
    assert verdicts["Better tracking gives more task success (Table II)"] == "untested"
    assert sum(v != "untested" for v in verdicts.values()) >= 3  # per-frame, sequential, ablation, attention
    assert "The paper's findings, tested" in md
    assert all(s["wall_s"] >= 0 for s in saved["stages"].values())


@pytest.mark.slow
def test_second_run_skips_every_stage(smoke_report, capsys):
    out, _ = smoke_report
    assert (
        main(["experiment", "--preset", "smoke", "--out", str(out), "--seeds", "1", "--encoders", "kinefuse"])
        == 0
    )
    err = capsys.readouterr().err
    assert "running" not in err and err.count("done, skipped") >= 8


def test_bad_experiment_arguments(tmp_path, capsys):
    assert main(["experiment", "--preset", "smoke", "--out", str(tmp_path), "--encoders", "nope"]) == 2
    assert "unknown nope" in capsys.readouterr().err
    # a --stages typo runs nothing and says so, instead of listing every stage as left to another run
    args = ["experiment", "--preset", "smoke", "--out", str(tmp_path / "typo"), "--stages", "evl-*"]
    assert main(args) == 2
    assert "--stages evl-*: matches none of this experiment's stages (data," in capsys.readouterr().err


@pytest.mark.slow
def test_with_manipulation_adds_table_ii(smoke_report, tmp_path_factory):
    from kinefuse.control.policy import PPOConfig, train_policy

    out, _ = smoke_report
    policy = tmp_path_factory.mktemp("policy") / "p"
    cfg = PPOConfig(timesteps=64, n_envs=1, n_steps=64, batch_size=32, n_epochs=1, net_arch=[16])
    train_policy(policy, cfg, log=lambda *a: None)
    # split as two processes would: this one runs only the ground-truth row and leaves the rest, no report
    part = run_experiment(
        "smoke",
        out,
        seeds=1,
        encoders=("kinefuse",),
        progress=False,
        manipulation=True,
        policy=str(policy),
        stages=("manip-gt",),
    )
    assert "manip-vonly-s0" in part["left"] and "manip-gt" not in part["left"]
    assert (out / "manip-gt" / "result.json").is_file() and not (out / "manip-vonly-s0").exists()
    report = run_experiment(
        "smoke", out, seeds=1, encoders=("kinefuse",), progress=False, manipulation=True, policy=str(policy)
    )
    man = report["results"]["manipulation"]
    assert set(man["successes"]) == {"gt", "vonly", "kinefuse"}
    assert set(man["successes"]["kinefuse"]) == {"0.0", "0.1", "0.3", "0.5", "0.7", "0.9"}
    for cell in man["successes"]["vonly"].values():
        assert set(cell) == {"mean", "std", "n"} and cell["mean"] >= 0
    assert (out / "plots" / "manipulation_tolerance.png").stat().st_size > 1000
    md = (out / "report.md").read_text()
    assert "Table II" in md and "| GT |" in md


def test_findings_rules_decide_as_declared():
    """The findings' rules on hand-made results: a clear KineFuse win, then a clear loss."""
    from kinefuse.experiment.findings import paper_findings

    def cells(pos, add=None, std=0.1):
        c = {"pos_cm": {"mean": pos, "std": std}}
        if add is not None:
            c["add_cm"] = {"mean": add, "std": 0.01}
        return {r: c for r in ("0.0", "0.5", "0.9")}

    def results(k, v):
        return {
            "sequential": {
                "kinefuse": cells(k),
                "vonly": cells(v),
                "finger_mlp": cells(k),
                "naive": cells(v),
                "joint16": cells(v),
            },
            "perframe": {"kinefuse": cells(0, 0.50), "vonly": cells(0, 0.55)},
            "ablation": {"full": cells(k), "zero_all": cells(k * 1.1)},
            "attention": {"kinefuse": {"0.5": {"trans": [[1.0, 0.0]], "rot": [[0.99, 0.01], [0.75, 0.25]]}}},
            "manipulation": {
                "successes": {
                    "gt": {"0.0": {"mean": 30.0}},
                    "kinefuse": {"0.0": {"mean": 20.0}},
                    "vonly": {"0.0": {"mean": 5.0}},
                    "finger_mlp": {"0.0": {"mean": 19.0}},
                    "naive": {"0.0": {"mean": 4.0}},
                }
            },
        }

    good = {f["finding"]: f["verdict"] for f in paper_findings(results(2.0, 4.0))}
    assert set(good.values()) == {"supported"}, good
    bad = {f["finding"]: f["verdict"] for f in paper_findings(results(4.0, 2.0))}
    assert bad["Sequential tracking amplifies the differences"] == "not"
    assert bad["Finger-level tokens beat flat and joint-level ones"] == "not"
