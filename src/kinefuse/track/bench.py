"""`kinefuse bench track [--preset cpu|paper] [--iterations N] [--json]`: Tracker.update() latency at 640x480.

A short episode is simulated once; V-only and KineFuse trackers of the preset (fresh weights: the cost does
not depend on them) are updated frame after frame, each from the true pose so that every update renders a
real view of the tool. They use the shipped kinefuse-cpu calibration and the episode's T_cam_palm, so every
update is scored and checked against the hand (centroid and contact rules) as the shipped tracker's is.
Reports the median and 95th percentile latency, Hz, the per-iteration breakdown (render, warp and XYZ maps,
network), in fp32 and bf16 autocast, and the peak memory. CUDA is used when present. The refinement passes
per update default to the shipped checkpoints' (their calibration's, what `Tracker.from_run` uses: 1).
"""

from __future__ import annotations

import resource
import warnings

import numpy as np

WARMUP = 5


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


def bench_track(preset: str, args) -> dict:
    import torch

    from kinefuse.config import get_preset
    from kinefuse.errors import InputError
    from kinefuse.hand import load_hand
    from kinefuse.models import make_model
    from kinefuse.objects import get_tool
    from kinefuse.sim import EpisodeConfig, simulate_episode
    from kinefuse.track.confidence import CalibrationWarning
    from kinefuse.track.demo import frames_of
    from kinefuse.track.offline import record_of
    from kinefuse.track.tracker import Tracker

    get_preset(preset)
    iterations = getattr(args, "iterations", None)
    if iterations is None:
        iterations = shipped_iterations()
    if iterations < 1:
        raise InputError(f"--iterations {iterations}: expected an integer >= 1")
    quick = bool(getattr(args, "quick", False))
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
    for enc in ("vonly", "kinefuse"):
        model = make_model(enc, preset, hand).to(device)
        for bf16 in (False, True):
            # recovery off: this times the update itself (fresh weights score "lost", and a registration
            # is timed on its own in docs/tracking.md)
            with warnings.catch_warnings():  # --iterations other than the calibration's: timed all the same
                warnings.simplefilter("ignore", CalibrationWarning)
                trk = Tracker(
                    model,
                    tool,
                    hand,
                    frames[0]["K"],
                    image_hw=(h, w),
                    bf16=bf16,
                    T_cam_palm=arrays["T_cam_palm"],
                    recovery=False,
                    calibration=calibration,
                    iterations=iterations,
                )
            trk.reset(frames[0]["T_cam_obj"])
            lat, parts = [], {}
            for k in range(WARMUP + n):
                fr = frames[k % len(frames)]
                trk.T = np.array(fr["T_cam_obj"], dtype=np.float64)  # every update starts on the tool
                res = trk.update(fr["rgb"], fr["depth"], record_of(fr), timestamp=float(k))
                if k >= WARMUP:
                    lat.append(res.timings_ms["total"])
                    for key, v in res.timings_ms.items():
                        if key.endswith("_per_iteration"):
                            parts.setdefault(key, []).append(v)
            tag = f"{enc}/{'bf16' if bf16 else 'fp32'}"
            out[f"{tag}/median_ms"] = round(float(np.median(lat)), 2)
            out[f"{tag}/p95_ms"] = round(float(np.percentile(lat, 95)), 2)
            out[f"{tag}/hz"] = round(1000.0 / float(np.median(lat)), 1)
            for key, v in parts.items():
                out[f"{tag}/{key.replace('_per_iteration', '')}_ms_per_iteration"] = round(
                    float(np.median(v)), 2
                )
    out["peak_rss_MB"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    return out
