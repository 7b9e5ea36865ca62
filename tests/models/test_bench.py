"""`kinefuse bench model` runs and reports every figure (smoke preset, one encoder, quick)."""

from argparse import Namespace

import pytest

from kinefuse.cli.bench import BENCHES
from kinefuse.models.bench import bench_model


@pytest.mark.slow
def test_bench_model_reports_figures():
    assert BENCHES["model"] == "kinefuse.models.bench:bench_model"
    out = bench_model("smoke", Namespace(quick=True, encoders=["kinefuse"], batch=4))
    assert out["preset"] == "smoke" and out["crops_per_s"] > 0
    assert out["kinefuse/visual_tokens"] == 16 and out["kinefuse/haptic_tokens"] == 4
    assert out["kinefuse/params"] > 10_000
    for key in (
        "fwd_fp32_pairs_per_s",
        "fwd_bwd_fp32_pairs_per_s",
        "fwd_bf16_pairs_per_s",
        "fwd_bwd_bf16_pairs_per_s",
        "refine2_fp32_ms",
        "refine2_bf16_ms",
    ):
        assert out[f"kinefuse/{key}"] > 0
    assert out["peak_rss_mb"] > 0


@pytest.mark.slow
def test_bench_track_times_the_requested_iterations():
    from kinefuse.errors import InputError
    from kinefuse.tracktools.bench import bench_track

    out = bench_track("smoke", Namespace(quick=True, iterations=1, interleaved=True))
    assert (
        out["processes"].startswith("one,")
        and out["iterations"] == 1
        and out["kinefuse/fp32/hz"] > 0
        and out["vonly/bf16/median_ms"] > 0
    )
    assert out["vonly/bf16/runtime"] == "torch" and out["kinefuse/fp32-torch/runtime"] == "torch"
    assert out["kinefuse-touch/fp32/hz"] > 0 and "kinefuse-touch/bf16/hz" not in out
    with pytest.raises(InputError, match="--iterations 0"):
        bench_track("smoke", Namespace(quick=True, iterations=0))
    with pytest.raises(InputError, match="--only 'kinefuse/fp16'"):
        bench_track("smoke", Namespace(quick=True, iterations=1, only="kinefuse/fp16"))


@pytest.mark.slow
def test_bench_track_defaults_to_the_shipped_trackers_iterations():
    """Without --iterations the bench times what `Tracker.from_run("kinefuse-cpu")` runs: the passes its
    calibration was fitted for."""
    from kinefuse.track.confidence import load_calibration
    from kinefuse.track.pretrained import pretrained
    from kinefuse.tracktools.bench import bench_track, shipped_iterations

    assert shipped_iterations() == load_calibration(pretrained("kinefuse-cpu")).iterations
    out = bench_track("smoke", Namespace(quick=True, iterations=None, interleaved=True))
    assert out["iterations"] == shipped_iterations()


@pytest.mark.slow
def test_bench_track_times_each_configuration_in_a_process_of_its_own(capfd):
    """The default: one child process per configuration, whose figures are the same keys as in turn."""
    from kinefuse.tracktools.bench import bench_track, configurations

    out = bench_track("smoke", Namespace(quick=True, iterations=1))
    assert out["processes"] == "one per configuration" and out["peak_rss_MB"] > 0
    for name, *_ in configurations():
        assert out[f"{name}/hz"] > 0 and out[f"{name}/runtime"] in ("onnx", "torch")
    assert out["kinefuse/fp32/runtime"] == "onnx" and out["kinefuse/fp32-torch/runtime"] == "torch"
