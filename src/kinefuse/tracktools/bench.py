"""`kinefuse bench track [--preset cpu|paper] [--iterations N] [--interleaved] [--json]`: Tracker.update()
latency at 640x480.

A short episode is simulated; V-only and KineFuse trackers of the preset (fresh weights: the cost does not
depend on them) are updated frame after frame, each from the true pose so that every update renders a real
view of the tool. They use the shipped kinefuse-cpu calibration and the episode's T_cam_palm, so every update
is scored and checked against the hand (centroid and contact rules) as the shipped tracker's is. Reports the
median and 95th percentile latency, Hz, the per-iteration breakdown (render, warp and XYZ maps, network), in
fp32 (the default runtime: ONNX Runtime on the CPU, `kinefuse.models.runtime`), fp32 in PyTorch
("fp32-torch") and bf16 autocast (PyTorch), and the peak memory. CUDA is used when present. The refinement
passes per update default to the shipped checkpoints' (their calibration's, what `Tracker.from_run` uses: 1).

By default each configuration runs in a process of its own, one after the other, the way a robot runs one
tracker (`processes` in the output; each child is `kinefuse bench track --only NAME/TAG --json`), and
`peak_rss_MB` is the largest child's. `--interleaved` runs them all in this process, updated in turn frame
after frame: a machine whose speed drifts slows them alike, so their ratios hold even where the absolute
rates move, but each then shares the caches and the allocator with the others.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import warnings

import numpy as np

WARMUP = 5
# (tag, bf16, runtime): the default, PyTorch in fp32, bf16 autocast
CONFIGURATIONS = (("fp32", False, None), ("fp32-torch", False, "torch"), ("bf16", True, None))
# the refiners timed: name, encoder, RefinerConfig overrides, the configurations (tags) it is timed in;
# "kinefuse-touch" reads the touch channels (recomputed every pass) with the split readout
MODELS = (
    ("vonly", "vonly", {}, ("fp32", "fp32-torch", "bf16")),
    ("kinefuse", "kinefuse", {}, ("fp32", "fp32-torch", "bf16")),
    ("kinefuse-touch", "kinefuse", {"touch": True, "readout": "split"}, ("fp32",)),
)


def shipped_calibration():
    """The shipped kinefuse-cpu checkpoint's calibration (the default one where it has none)."""
    import warnings

    from kinefuse.track.confidence import CalibrationWarning, load_calibration
    from kinefuse.track.pretrained import CHECKPOINTS

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CalibrationWarning)
        return load_calibration(CHECKPOINTS / "kinefuse-cpu")


def shipped_iterations() -> int:
    """The refinement passes per update of the shipped kinefuse-cpu tracker (its calibration's)."""
    from kinefuse.track.tracker import PAPER_ITERATIONS

    return shipped_calibration().iterations or PAPER_ITERATIONS


def configurations() -> list[tuple[str, str, str, dict, bool, str | None]]:
    """Every configuration timed: (name/tag, encoder, tag, RefinerConfig overrides, bf16, runtime)."""
    return [
        (f"{name}/{tag}", encoder, tag, overrides, bf16, runtime)
        for name, encoder, overrides, tags in MODELS
        for tag, bf16, runtime in CONFIGURATIONS
        if tag in tags
    ]


def bench_track(preset: str, args) -> dict:
    from kinefuse.config import get_preset
    from kinefuse.errors import InputError

    get_preset(preset)
    iterations = getattr(args, "iterations", None)
    if iterations is None:
        iterations = shipped_iterations()
    if iterations < 1:
        raise InputError(f"--iterations {iterations}: expected an integer >= 1")
    quick = bool(getattr(args, "quick", False))
    only = getattr(args, "only", None)
    names = [c[0] for c in configurations()]
    if only is not None:
        if only not in names:
            raise InputError(f"--only {only!r}: not a configuration (choose from {', '.join(names)})")
        return _time_in_turn(preset, [c for c in configurations() if c[0] == only], iterations, quick)
    if getattr(args, "interleaved", False):
        out = _time_in_turn(preset, configurations(), iterations, quick)
        return {"processes": "one, configurations updated in turn", **out}
    return _time_one_per_process(preset, iterations, quick)


def _time_one_per_process(preset: str, iterations: int, quick: bool) -> dict:
    """Each configuration in a child process of its own, one after the other."""
    out: dict = {"processes": "one per configuration"}
    rss = []
    for name, *_ in configurations():
        if (
            name.endswith("/fp32-torch")
            and out.get(name.replace("fp32-torch", "fp32") + "/runtime") == "torch"
        ):
            continue  # the default is PyTorch here already (no onnxruntime, or CUDA)
        cmd = [sys.executable, "-m", "kinefuse.cli.main", "bench", "track", "--preset", preset, "--json"]
        cmd += ["--only", name, "--iterations", str(iterations)] + (["--quick"] if quick else [])
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
            raise RuntimeError(f"bench track --only {name}: exit code {proc.returncode}: {tail}")
        child = json.loads(proc.stdout)
        rss.append(child.pop("peak_rss_MB"))
        out.update(child)
    out["peak_rss_MB"] = max(rss)
    return out


def _time_in_turn(preset: str, configs: list, iterations: int, quick: bool) -> dict:
    """Build a tracker per configuration and update them in turn, frame after frame, in this process."""
    import torch

    from kinefuse.hand import load_hand
    from kinefuse.models import make_model
    from kinefuse.objects import get_tool
    from kinefuse.sim import EpisodeConfig, simulate_episode
    from kinefuse.track.confidence import CalibrationWarning
    from kinefuse.track.config import TrackerConfig
    from kinefuse.track.tracker import Tracker
    from kinefuse.tracktools.demo import frames_of
    from kinefuse.tracktools.offline import record_of

    n = 10 if quick else 60
    w, h = (160, 120) if quick else (640, 480)
    arrays, _ = simulate_episode(EpisodeConfig(frames=20, occluders="none", width=w, height=h), 1)
    frames = frames_of(arrays)
    hand, tool = load_hand(), get_tool("pencil")
    device = "cuda" if torch.cuda.is_available() else "cpu"
    out: dict = {
        "preset": preset,
        "image": f"{w}x{h}",
        "updates_timed": n,
        "device": device,
        "threads": torch.get_num_threads(),
        "iterations": iterations,
    }
    calibration = shipped_calibration()
    trackers, models = {}, {}
    for name, encoder, tag, overrides, bf16, runtime in configs:
        enc = name.split("/")[0]
        if enc not in models:
            models[enc] = make_model(encoder, preset, hand, **overrides).to(device)
        if tag == "fp32-torch" and trackers.get(f"{enc}/fp32") is not None:
            if trackers[f"{enc}/fp32"].runtime == "torch":
                continue  # the default is PyTorch here already (no onnxruntime, or CUDA)
        # recovery off: this times the update itself (fresh weights score "lost", and a registration
        # is timed on its own in docs/tracking.md)
        with warnings.catch_warnings():  # --iterations other than the calibration's: timed all the same
            warnings.simplefilter("ignore", CalibrationWarning)
            trk = Tracker(
                models[enc],
                tool,
                hand,
                frames[0]["K"],
                image_hw=(h, w),
                T_cam_palm=arrays["T_cam_palm"],
                calibration=calibration,
                # runtime None: the default, which is PyTorch on CUDA
                config=TrackerConfig(iterations=iterations, bf16=bf16, recovery=False, runtime=runtime),
            )
        trk.reset(frames[0]["T_cam_obj"])
        trackers[name] = trk
        out[f"{name}/runtime"] = trk.runtime
    # every configuration updated in turn, frame after frame: a machine whose speed drifts (a shared or
    # throttled CPU) slows them alike, so their ratios hold even where the absolute rates move between runs
    lat: dict[str, list[float]] = {name: [] for name in trackers}
    parts: dict[str, dict[str, list[float]]] = {name: {} for name in trackers}
    for k in range(WARMUP + n):
        fr = frames[k % len(frames)]
        for name, trk in trackers.items():
            trk.T = np.array(fr["T_cam_obj"], dtype=np.float64)  # every update starts on the tool
            res = trk.update(fr["rgb"], fr["depth"], record_of(fr), timestamp=float(k))
            if k >= WARMUP:
                lat[name].append(res.timings_ms["total"])
                for key, v in res.timings_ms.items():
                    if key.endswith("_per_iteration"):
                        parts[name].setdefault(key, []).append(v)
    for name in trackers:
        out[f"{name}/median_ms"] = round(float(np.median(lat[name])), 2)
        out[f"{name}/p95_ms"] = round(float(np.percentile(lat[name], 95)), 2)
        out[f"{name}/hz"] = round(1000.0 / float(np.median(lat[name])), 1)
        for key, v in parts[name].items():
            part = key.replace("_per_iteration", "")
            out[f"{name}/{part}_ms_per_iteration"] = round(float(np.median(v)), 2)
    out["peak_rss_MB"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    return out
