"""`kinefuse bench generate`: end-to-end generation speed and worker memory.

Figures: docs/benchmarks.md, "## generate".

Measures `kinefuse.data.generate.generate` end to end (physics, RGB-D render at 640x480, haptic sensors,
compressed atomic write, manifest) with 1 and 2 worker processes, on mixed clean/occluded episodes of 150
frames. Target on a 2-core CPU: 3,000 frames in under 60 s with 2 workers (>= 50 frames/s), < 2 GB per worker.
"""

from __future__ import annotations

import datetime
import os
import platform
import tempfile

from kinefuse.data import io

TARGET_FRAMES_PER_S = 50.0
TARGET_RSS_MB = 2048.0


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def bench_generate(preset: str, args) -> dict:
    """Frames/s and peak worker RSS of `generate` with 1 and 2 workers.

    Args:
        preset: model preset (unused: generation does not depend on it; recorded).
        args: namespace with `quick` (2 episodes of 8 frames per setting, for tests) — otherwise 2 workers
            generate 20 episodes x 150 frames (3,000 frames) and 1 worker 6 x 150.

    Returns:
        Flat dict of figures (frames/s, s per frame in simulation and in writing, MB per frame on disk, peak
        RSS per worker in MB, whether the targets are met, machine and date).
    """
    from kinefuse.data.generate import generate

    quick = bool(getattr(args, "quick", False))
    frames = 8 if quick else 150
    settings = [(1, 2 if quick else 6), (2, 2 if quick else 20)]
    out: dict = {
        "machine": f"{_cpu_model()}, {os.cpu_count()} cores",
        "date_utc": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M"),
        "mujoco_gl": os.environ.get("MUJOCO_GL", ""),
        "image": "640x480",
        "frames_per_episode": frames,
        "preset": preset,
    }
    for workers, episodes in settings:
        with tempfile.TemporaryDirectory(prefix="kinefuse-bench-") as tmp:
            s = generate(
                os.path.join(tmp, "ds"),
                episodes=episodes,
                frames=frames,
                occluders="mixed",
                seed=0,
                workers=workers,
                in_process=False,
                progress=True,
            )
            n = s["frames_generated"]
            size = sum(e["bytes"] for e in s["manifest"]["episodes"])
            io.check_manifest(os.path.join(tmp, "ds"))
        key = f"w{workers}"
        out[f"{key}_frames"] = n
        out[f"{key}_wall_s"] = round(s["wall_s"], 2)
        out[f"{key}_frames_per_s"] = round(s["frames_per_s"], 2)
        out[f"{key}_sim_ms_per_frame"] = round(1000 * s["sim_s"] / n, 2)
        out[f"{key}_write_ms_per_frame"] = round(1000 * s["write_s"] / n, 2)
        out[f"{key}_mb_per_frame"] = round(size / n / 1e6, 3)
        out[f"{key}_worker_peak_rss_mb"] = round(s["worker_max_rss_mb"], 1)
    out["target_frames_per_s_met"] = out["w2_frames_per_s"] >= TARGET_FRAMES_PER_S
    out["target_rss_met"] = max(out["w1_worker_peak_rss_mb"], out["w2_worker_peak_rss_mb"]) < TARGET_RSS_MB
    return out
