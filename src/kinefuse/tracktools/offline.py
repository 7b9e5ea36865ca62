"""Offline tracking of a recorded or simulated episode with one or more trackers, and what a person looks at:
a table of errors and rates, a side-by-side video with every model's overlay, an error-versus-step plot and a
Rerun recording (`rerun FILE.rrd`) with the image, depth, true and estimated poses, hand links and haptics.

Used by `kinefuse demo` (V-only against KineFuse on a newly simulated occluded episode) and `kinefuse track`
(any checkpoint on any episode file in the documented schema).
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

from kinefuse.data.show import COLOURS, draw_pose
from kinefuse.geometry.metrics import angular_error_deg, axis_error_deg, position_error_cm, roll_error_deg
from kinefuse.haptic_layout import CH_FORCE
from kinefuse.track.inputs import HapticRecord
from kinefuse.track.step import haptic_record
from kinefuse.track.tracker import Tracker

VIDEO_FPS = 15  # (Hz) playback rate of the side-by-side video
STATUS_COLOURS = {"ok": (60, 220, 60), "uncertain": (255, 190, 0), "lost": (255, 60, 60)}  # RGB


def record_of(frame: dict) -> HapticRecord | None:
    """The haptic record of one frame: its "record" (frames of a `kinefuse.track.source.Source`; None when
    none arrived), else the newest step of its haptic window."""
    if "record" in frame:
        return frame["record"]
    return haptic_record(frame["haptics"])


def has_truth(frames: list[dict]) -> bool:
    """True when every frame carries a ground-truth pose (a recording without one has T_cam_obj None)."""
    return all(f.get("T_cam_obj") is not None for f in frames)


def track_frames(
    trackers: dict[str, Tracker], frames: list[dict], fps: float = 30.0, T_init: np.ndarray | None = None
) -> dict:
    """Run every tracker over the frames from `T_init` (default: the first frame's true pose).

    A frame's "timestamp" (s) is used when present, else t / fps. Without ground truth the errors are NaN.

    Returns {name: {"T": T,4,4, "pos_cm": T, "ang_deg": T, "axis_deg": T, "roll_deg": T, "ms": T,
    "status": [str], "score": T, "note": [str]}}: the geodesic angle, the long axis' angle and the roll about
    it (NaN for a tool symmetric about its axis, whose roll is not defined), and the status, score and note of
    every `TrackResult`.
    """
    out = {}
    truth = has_truth(frames)
    for name, trk in trackers.items():
        trk.reset(frames[0]["T_cam_obj"] if T_init is None else T_init)
        T, ms, status, score, note = [], [], [], [], []
        for t, fr in enumerate(frames):
            t0 = time.perf_counter()
            res = trk.update(
                fr["rgb"],
                fr["depth"],
                record_of(fr),
                timestamp=fr.get("timestamp", t / fps),
                haptics_timestamp=fr.get("haptics_timestamp"),
            )
            ms.append((time.perf_counter() - t0) * 1e3)
            T.append(res.T_cam_obj)
            status.append(res.status)
            score.append(res.score)
            note.append(res.note)
        T = np.stack(T)
        nan = np.full(len(T), np.nan)
        G = np.stack([f["T_cam_obj"] for f in frames]) if truth else None
        axis = trk.tool.axis
        out[name] = {
            "T": T,
            "pos_cm": position_error_cm(T, G) if truth else nan,
            "ang_deg": angular_error_deg(T, G, trk.tool.symmetry, axis) if truth else nan,
            "axis_deg": axis_error_deg(T, G, axis) if truth else nan,
            "roll_deg": roll_error_deg(T, G, axis) if truth and trk.tool.symmetry == "none" else nan,
            "ms": np.array(ms),
            "status": status,
            "score": np.array(score),
            "note": note,
        }
    return out


def mean_or_none(a: np.ndarray) -> float | None:
    """The mean of a per-frame error, or None where there is none (no frames, or no ground truth: NaN)."""
    a = np.asarray(a)
    return float(a.mean()) if len(a) and np.all(np.isfinite(a)) else None


# The error columns of `kinefuse demo` / `kinefuse track` and `kinefuse evaluate`, and what they mean
ERROR_COLUMNS = ("pos err (cm)", "long axis (deg)", "roll (deg)", "geodesic (deg)")
ERROR_LEGEND = (
    "long axis: the angle between the true and estimated long axes, the angle that matters for a slender "
    "tool; roll: about that axis, which a small crop of a thin tool cannot see; geodesic: the whole "
    "rotation, which counts both"
)


def summary_table(results: dict, jump_mm: float | None = None) -> str:
    """A short text table per model: mean position error, long-axis angle, roll about the axis and geodesic
    angle (n/a without ground truth; roll n/a for an axis-symmetric tool), update rate, and the proxy
    metrics: temporal jitter (mm) and tracking failures (jumps > FAILURE_JUMP_MM)."""
    from kinefuse.tracktools.proxy import FAILURE_JUMP_MM, proxy_metrics

    jump_mm = FAILURE_JUMP_MM if jump_mm is None else jump_mm
    pos_h, axis_h, roll_h, ang_h = ERROR_COLUMNS
    lines = [
        f"{'model':<12} {pos_h:>12} {axis_h:>15} {roll_h:>10} "
        f"{ang_h:>14} {'Hz':>7} {'jitter (mm)':>11} {f'fails >{jump_mm:g}mm':>12}"
    ]

    def mean(a: np.ndarray, fmt: str) -> str:
        m = mean_or_none(a)
        return "n/a" if m is None else format(m, fmt)

    for name, r in results.items():
        hz = 1000.0 / float(np.median(r["ms"]))
        px = proxy_metrics(r["T"], jump_mm=jump_mm)
        pos, ang = mean(r["pos_cm"], ".2f"), mean(r["ang_deg"], ".1f")
        axis, roll = mean(r["axis_deg"], ".1f"), mean(r["roll_deg"], ".1f")
        lines.append(
            f"{name:<12} {pos:>12} {axis:>15} {roll:>10} {ang:>14} {hz:>7.1f} {px['jitter_mm']:>11.2f} "
            f"{px['failures']:>12d}"
        )
    return "\n".join(lines)


def write_video(results: dict, frames: list[dict], tool, path: Path) -> Path:
    """Side-by-side MP4 (one panel per model): the true pose in white, the estimate in the model's colour."""
    from kinefuse.fileio import atomic_output

    panels = []
    for t, fr in enumerate(frames):
        row = []
        for name, r in results.items():
            img = np.ascontiguousarray(fr["rgb"]).copy()
            if fr.get("T_cam_obj") is not None:
                draw_pose(img, fr["K"], fr["T_cam_obj"], tool, COLOURS["truth"])
            draw_pose(img, fr["K"], r["T"][t], tool, COLOURS.get(name, (255, 200, 0)), 2)
            text = f"{name}  step {t}  {r['pos_cm'][t]:.1f} cm  {r['ang_deg'][t]:.0f} deg"
            if not np.isfinite(r["pos_cm"][t]):
                text = f"{name}  step {t}  (no ground truth)"
            cv2.putText(img, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
            if "status" in r:  # the tracker's confidence: green ok, amber uncertain, red lost
                st = r["status"][t]
                colour = STATUS_COLOURS.get(st, (255, 255, 255))
                cv2.putText(
                    img,
                    f"{st} {r['score'][t]:.2f}",
                    (8, 44),
                    cv2.FONT_HERSHEY_SIMPLEX,
                    0.55,
                    colour,
                    1,
                    cv2.LINE_AA,
                )
            row.append(img)
        panels.append(np.concatenate(row, axis=1))
    h, w = panels[0].shape[:2]
    with atomic_output(path) as tmp:
        vw = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), VIDEO_FPS, (w, h))
        if not vw.isOpened():
            raise OSError(f"{path}: OpenCV cannot write MP4 here")
        for p in panels:
            vw.write(cv2.cvtColor(p, cv2.COLOR_RGB2BGR))
        vw.release()
    still = panels[still_index(frames, len(panels))]
    cv2.imwrite(str(Path(path).with_suffix(".png")), cv2.cvtColor(still, cv2.COLOR_RGB2BGR))
    return Path(path)


def still_index(frames: list[dict], n: int) -> int:
    """The frame the video's still (`tracking.png`) shows: the last frame of the first stretch where the
    least of the tool is seen (its mask's pixels), after the first 20; frame 35 without masks."""
    if n <= 20 or any(f.get("mask") is None for f in frames[:n]):
        return min(35, n - 1)
    seen = np.array([int(np.count_nonzero(f["mask"])) for f in frames[:n]])
    k = 20 + int(np.argmin(seen[20:]))
    while k + 1 < n and seen[k + 1] == seen[k]:
        k += 1
    return k


def write_error_plot(results: dict, path: Path, title: str) -> Path:
    """Position and angular error versus tracking step, one line per model (the angle: the long axis' solid,
    the geodesic, which adds the roll about that axis, dotted); without ground truth, the frame-to-frame
    position jump (mm, the failure threshold dashed) and rotation step (deg) instead."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from kinefuse.tracktools.proxy import FAILURE_JUMP_MM, jumps_mm

    truth = all(np.all(np.isfinite(r["pos_cm"])) for r in results.values())
    fig, axs = plt.subplots(1, 2, figsize=(10, 3.4))
    for name, r in results.items():
        colour = np.array(COLOURS.get(name, (255, 200, 0))) / 255.0
        if truth:
            axs[0].plot(r["pos_cm"], label=name, color=colour)
            axs[1].plot(r["axis_deg"], label=f"{name}: long axis", color=colour)
            axs[1].plot(r["ang_deg"], label=f"{name}: geodesic", color=colour, linestyle=":", linewidth=1)
        else:
            R = r["T"][:, :3, :3]
            cos = (np.einsum("tij,tij->t", R[:-1], R[1:]) - 1.0) / 2.0
            axs[0].plot(jumps_mm(r["T"]), label=name, color=colour)
            axs[1].plot(np.degrees(np.arccos(np.clip(np.r_[1.0, cos], -1, 1))), label=name, color=colour)
    if truth:
        axs[0].set(xlabel="tracking step", ylabel="position error (cm)", title=title)
        axs[1].set(xlabel="tracking step", ylabel="angular error (deg)", title=title)
    else:
        axs[0].axhline(FAILURE_JUMP_MM, color="grey", linestyle="--", linewidth=1)
        axs[0].set(xlabel="tracking step", ylabel="position step (mm)", title=f"{title} (no ground truth)")
        axs[1].set(xlabel="tracking step", ylabel="rotation step (deg)", title=f"{title} (no ground truth)")
    axs[0].legend()
    if truth:
        axs[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def _half_mm(depth_m: np.ndarray) -> np.ndarray:
    """Depth at half resolution (nearest: every second pixel) in uint16 millimetres."""
    return np.round(depth_m[::2, ::2] * 1000.0).astype(np.uint16)


def write_rerun(
    results: dict, frames: list[dict], hand, T_cam_palm: np.ndarray, path: Path, fps: float = 30.0
):
    """A Rerun recording: camera image and depth, true and estimated tool poses, hand links, haptic traces."""
    import rerun as rr

    from kinefuse.fileio import atomic_output

    with atomic_output(path) as tmp:
        rec = rr.RecordingStream("kinefuse")
        rec.save(str(tmp))
        K = frames[0]["K"]
        H, W = frames[0]["rgb"].shape[:2]
        rec.log("camera", rr.Pinhole(image_from_camera=K, width=W, height=H), static=True)
        K_half = np.diag([0.5, 0.5, 1.0]) @ K  # depth is logged at half resolution to keep the file small
        rec.log(
            "depth_camera", rr.Pinhole(image_from_camera=K_half, width=W // 2, height=H // 2), static=True
        )
        tips = [f.tip_link for f in hand.fingers]
        for t, fr in enumerate(frames):
            rec.set_time("frame", sequence=t)
            rec.set_time("time", duration=fr.get("timestamp", t / fps))
            rec.log("camera/rgb", rr.Image(fr["rgb"]).compress(jpeg_quality=90))
            rec.log(
                "camera/depth", rr.DepthImage(np.round(fr["depth"] * 1000).astype(np.uint16), meter=1000.0)
            )
            poses = {name: r["T"][t] for name, r in results.items()}
            if fr.get("T_cam_obj") is not None:
                poses = {"truth": fr["T_cam_obj"], **poses}
            for name, T in poses.items():
                rec.log(
                    f"world/tool/{name}",
                    rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]),
                    rr.TransformAxes3D(0.05),
                )
            for name, r in results.items():
                if "score" in r:
                    rec.log(f"confidence/score/{name}", rr.Scalars(float(r["score"][t])))
                if np.isfinite(r["pos_cm"][t]):
                    rec.log(f"errors/pos_cm/{name}", rr.Scalars(float(r["pos_cm"][t])))
                    rec.log(f"errors/ang_deg/{name}", rr.Scalars(float(r["ang_deg"][t])))
            if fr.get("haptics") is None:  # a source frame without a haptic record: nothing to draw
                continue
            q = fr["haptics"][:, -1, 0].astype(np.float64)
            links = hand.fk(q)
            pts = np.stack([links[name][:3, 3] for name in hand.link_names])
            pts_cam = pts @ T_cam_palm[:3, :3].T + T_cam_palm[:3, 3]
            rec.log("world/hand/links", rr.Points3D(pts_cam, radii=0.004))
            tip_cam = np.stack([links[n][:3, 3] for n in tips]) @ T_cam_palm[:3, :3].T + T_cam_palm[:3, 3]
            # one reading per finger with a contact sensor (contact_mask is finger-major, as the fingers)
            sensed = iter(fr["haptics"][hand.contact_mask, -1, 2])
            contact = [next(sensed) if f.contact else 0.0 for f in hand.fingers]
            rec.log(
                "world/hand/tips",
                rr.Points3D(
                    tip_cam, radii=0.012, colors=[(255, 60, 60) if c else (200, 200, 200) for c in contact]
                ),
            )
            for j, name in enumerate(hand.joint_names):
                rec.log(f"haptics/joint_pos/{name}", rr.Scalars(float(fr["haptics"][j, -1, 0])))
            for j in np.nonzero(hand.ft_mask)[0]:
                rec.log(
                    f"haptics/force/{hand.joint_names[j]}",
                    rr.Scalars(float(np.linalg.norm(fr["haptics"][j, -1, CH_FORCE]))),
                )
            for f, c in zip(hand.fingers, contact, strict=True):
                if f.contact:
                    rec.log(f"haptics/contact/{f.name}", rr.Scalars(float(c)))
        rec.flush()
        rec.disconnect()
    return Path(path)
