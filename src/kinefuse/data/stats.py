"""`dataset_stats`: what a dataset folder holds (counts, motion ranges, visibility, contacts, forces, drops).

Reads the manifest and each episode's small per-frame arrays (never an image), after checking every file's
sha256 against the manifest (~1 s per GB; `verify=False` skips it).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from kinefuse import schema as S
from kinefuse.data import io

VIS_BINS = np.linspace(0.0, 1.0, 11)  # visible-fraction histogram edges
# A hidden window: a run of at least HIDDEN_MIN_FRAMES frames with visible_fraction < HIDDEN_VISIBLE_MAX (most
# of the tool hidden for 1 s at 30 Hz). The data decides, whatever made it: `kinefuse data stats` and
# `kinefuse evaluate --mode sequential` count the same windows (`hidden_windows`).
HIDDEN_VISIBLE_MAX = 0.25
HIDDEN_MIN_FRAMES = 30


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, end) of every maximal run of True in a 1-D boolean array, end exclusive."""
    edges = np.flatnonzero(np.diff(np.r_[0, np.asarray(mask, bool).astype(np.int8), 0]))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def hidden_windows(
    visible_fraction: np.ndarray,
    visible_max: float = HIDDEN_VISIBLE_MAX,
    min_frames: int = HIDDEN_MIN_FRAMES,
) -> list[tuple[int, int]]:
    """The hidden windows of one episode: (start, end) frames, end exclusive, of every run of at least
    `min_frames` frames with visible_fraction < `visible_max`."""
    runs = true_runs(np.asarray(visible_fraction, dtype=np.float64) < visible_max)
    return [(a, b) for a, b in runs if b - a >= min_frames]


def rotation_range_deg(T_cam_obj: np.ndarray) -> float:
    """Largest geodesic angle (deg) between the tool orientation at frame 0 and any frame.

    Args:
        T_cam_obj: (T, 4, 4) poses.
    """
    R = np.asarray(T_cam_obj)[:, :3, :3]
    cos = (np.einsum("ij,tij->t", R[0], R) - 1.0) / 2.0  # trace(R0^T Rt) = sum_ij R0_ij Rt_ij
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).max())


def translation_range_cm(T_cam_obj: np.ndarray) -> float:
    """Largest distance (cm) between the tool position at frame 0 and any frame; T_cam_obj (T, 4, 4)."""
    p = np.asarray(T_cam_obj)[:, :3, 3]
    return float(np.linalg.norm(p - p[0], axis=1).max() * 100.0)


def _summary(values: list[float]) -> dict:
    if not values:
        return {"mean": None, "min": None, "max": None}
    a = np.asarray(values, dtype=np.float64)
    return {"mean": float(a.mean()), "min": float(a.min()), "max": float(a.max())}


def _finger_groups(attrs: dict, n_joints: int) -> tuple[list[str], np.ndarray]:
    """(finger names, (J,) finger index per joint) from the attributes; one group per joint if absent."""
    if S.ATTR_JOINT_FINGER in attrs:
        jf = np.asarray(json.loads(attrs[S.ATTR_JOINT_FINGER]), dtype=int)
        if jf.shape == (n_joints,):
            n = int(jf.max()) + 1
            names = json.loads(attrs.get(S.ATTR_FINGER_NAMES, "null")) or [f"finger{i}" for i in range(n)]
            return [str(x) for x in names][:n], jf
    return [f"joint{j}" for j in range(n_joints)], np.arange(n_joints)


class _Acc:
    """Accumulates per-episode figures of one split."""

    def __init__(self) -> None:
        self.episodes = self.frames = self.clean = self.occluded = self.dropped = 0
        self.clean_frames = self.occluded_frames = 0
        self.rot: list[float] = []
        self.trans: list[float] = []
        self.vis = np.zeros(len(VIS_BINS) - 1, dtype=np.int64)
        self.contact_frames: dict[str, int] = {}
        self.finger_frames: dict[str, int] = {}
        self.force_norm: list[np.ndarray] = []
        self.force_min = np.full(3, np.inf)
        self.force_max = np.full(3, -np.inf)
        self.pen_max = 0.0
        self.objects: dict[str, int] = {}
        self.tips_hist = np.zeros(3, dtype=np.int64)  # frames with 0, 1, >= 2 fingertips in contact
        self.motions: dict[str, int] = {}
        self.gravcomp: list[float] = []
        self.wrench: list[float] = []  # the motion's own bound of the external force on the tool, N
        self.handover_guide: dict[str, float] = {}
        self.tool_tips_hist = np.zeros(3, dtype=np.int64)  # motion-recorded fingertips on the tool itself
        self.tool_tips_episodes = 0
        self.windows: list[int] = []  # lengths (frames) of the hidden windows, `hidden_windows`
        self.window_episodes = 0
        self.longest_hidden = 0  # the longest run of frames with visible_fraction < HIDDEN_VISIBLE_MAX
        self.scheduled_windows = 0  # windows the moving occluder of occluders="windows" was scheduled for
        self.moving_episodes = 0

    def add(self, attrs: dict, low: dict[str, np.ndarray]) -> None:
        T = low[S.JOINT_POS].shape[0]
        occluded = S.is_occluded(attrs)
        self.episodes += 1
        self.frames += T
        self.occluded += occluded
        self.clean += not occluded
        self.occluded_frames += T if occluded else 0
        self.clean_frames += 0 if occluded else T
        self.dropped += int(attrs[S.ATTR_DROPPED])
        obj = attrs[S.ATTR_OBJECT_NAME]
        self.objects[obj] = self.objects.get(obj, 0) + 1
        self.rot.append(rotation_range_deg(low[S.T_CAM_OBJ]))
        self.trans.append(translation_range_cm(low[S.T_CAM_OBJ]))
        self.vis += np.histogram(np.clip(low[S.VISIBLE_FRACTION], 0, 1), bins=VIS_BINS)[0]
        vis = low[S.VISIBLE_FRACTION]
        wins = hidden_windows(vis)
        self.windows += [b - a for a, b in wins]
        self.window_episodes += bool(wins)
        runs = true_runs(np.asarray(vis) < HIDDEN_VISIBLE_MAX)
        self.longest_hidden = max([self.longest_hidden] + [b - a for a, b in runs])
        moving = [o for o in S.occluder_list(attrs) if isinstance(o, dict) and o.get("moving") == "windows"]
        self.moving_episodes += bool(moving)
        self.scheduled_windows += sum(len(o.get("windows", [])) for o in moving)
        names, jf = _finger_groups(attrs, low[S.JOINT_POS].shape[1])
        contact = low[S.CONTACT].astype(bool)
        n_tips = np.zeros(T, dtype=np.int64)
        for i, name in enumerate(names):
            in_contact = contact[:, jf == i].any(axis=1)
            n_tips += in_contact
            self.contact_frames[name] = self.contact_frames.get(name, 0) + int(in_contact.sum())
            self.finger_frames[name] = self.finger_frames.get(name, 0) + T
        self.tips_hist += _count_012(n_tips)
        sim = _sim_attrs(attrs)
        mo = sim.get("motion", {})
        mo = mo if isinstance(mo, dict) else {}
        motion = str(mo.get("name", "unknown"))
        self.motions[motion] = self.motions.get(motion, 0) + 1
        # a motion that sets the tool's gravity compensation itself (held: 0 from frame 0) records it
        gc = mo.get("tool_gravcomp", sim.get("randomisation", {}).get("tool_gravcomp"))
        if gc is not None:
            self.gravcomp.append(float(gc))
        if mo.get("external_wrench_N") is not None:
            self.wrench.append(float(mo["external_wrench_N"]))
        for k in ("handover_s", "handover_guide_force_max_N", "handover_guide_torque_max_Nm"):
            if mo.get(k) is not None:
                self.handover_guide[k] = max(self.handover_guide.get(k, 0.0), float(mo[k]))
        tips = mo.get("tool_fingertips")
        if isinstance(tips, list):
            self.tool_tips_hist += _count_012(np.asarray(tips, dtype=np.int64))
            self.tool_tips_episodes += 1
        ft = low[S.FT_AVAILABLE].astype(bool)
        f = low[S.FORCE][ft]  # (n, 3) readings of joints with F/T
        if f.size:
            self.force_norm.append(np.linalg.norm(f, axis=1))
            self.force_min = np.minimum(self.force_min, f.min(axis=0))
            self.force_max = np.maximum(self.force_max, f.max(axis=0))
        self.pen_max = max(self.pen_max, float(low[S.PENETRATION_M].max()))

    def result(self) -> dict:
        norms = np.concatenate(self.force_norm) if self.force_norm else np.zeros(0)
        has_f = bool(norms.size)
        return {
            "episodes": self.episodes,
            "frames": self.frames,
            "clean_episodes": self.clean,
            "occluded_episodes": self.occluded,
            "clean_frames": self.clean_frames,
            "occluded_frames": self.occluded_frames,
            "objects": dict(sorted(self.objects.items())),
            "rotation_range_deg": _summary(self.rot),
            "translation_range_cm": _summary(self.trans),
            "visible_fraction_hist": {"edges": VIS_BINS.round(2).tolist(), "counts": self.vis.tolist()},
            "contact_rate": {
                k: self.contact_frames[k] / max(self.finger_frames[k], 1) for k in self.contact_frames
            },
            "force_norm_N": {
                "mean": float(norms.mean()) if has_f else None,
                "p99": float(np.percentile(norms, 99)) if has_f else None,
                "max": float(norms.max()) if has_f else None,
            },
            "force_axis_range_N": {
                "min": self.force_min.tolist() if has_f else None,
                "max": self.force_max.tolist() if has_f else None,
            },
            "dropped_episodes": self.dropped,
            "dropped_share": self.dropped / max(self.episodes, 1),
            "fingertips_in_contact_share": _shares_012(self.tips_hist),
            "tool_support": self._support(),
            "hidden_windows": self._hidden(),
            "max_penetration_mm": self.pen_max * 1000.0,
        }

    def _hidden(self) -> dict:
        """The hidden windows (`hidden_windows`: >= HIDDEN_MIN_FRAMES frames with visible_fraction <
        HIDDEN_VISIBLE_MAX) and what the moving occluder was scheduled for."""
        n = np.asarray(self.windows, dtype=np.float64)
        return {
            "visible_max": HIDDEN_VISIBLE_MAX,
            "min_frames": HIDDEN_MIN_FRAMES,
            "windows": len(self.windows),
            "episodes_with_windows": self.window_episodes,
            "mean_frames": float(n.mean()) if n.size else None,
            "min_frames_seen": int(n.min()) if n.size else None,
            "max_frames_seen": int(n.max()) if n.size else None,
            "hidden_frames": int(n.sum()),
            "hidden_share": float(n.sum()) / max(self.frames, 1),
            "longest_hidden_run_frames": int(self.longest_hidden),
            "moving_occluder_episodes": self.moving_episodes,
            "scheduled_windows": self.scheduled_windows,
        }

    def _support(self) -> dict:
        """What holds the tool besides the fingers: the motion sources, the share of the tool's weight the
        simulator carries over the recorded frames (body gravity compensation; a motion's own figure,
        sim_attrs["motion"]["tool_gravcomp"], where it records one, else the scene's randomised one), the
        bound of the guide's wrench on the tool (guided), and what motions that record them report: the
        external force on the tool after frame 0, their hand-over guide (before frame 0, not recorded) and the
        share of frames with 0, 1, 2+ fingertips on the tool itself (not on another fingertip)."""
        from kinefuse.sim.motions import GUIDE_FORCE_MAX_N, GUIDE_TORQUE_MAX_NM

        return {
            "motions": dict(sorted(self.motions.items())),
            "weight_compensated": _summary(self.gravcomp),
            "guide_force_max_N": GUIDE_FORCE_MAX_N if "guided" in self.motions else None,
            "guide_torque_max_Nm": GUIDE_TORQUE_MAX_NM if "guided" in self.motions else None,
            "motion_external_force_max_N": max(self.wrench) if self.wrench else None,
            "motion_handover": dict(sorted(self.handover_guide.items())) or None,
            "tool_fingertips_share": _shares_012(self.tool_tips_hist) if self.tool_tips_episodes else None,
            "tool_fingertips_episodes": self.tool_tips_episodes,
        }


def _count_012(n: np.ndarray) -> np.ndarray:
    """(3,) how many of the per-frame counts `n` are 0, 1 and >= 2."""
    return np.bincount(np.minimum(n, 2), minlength=3)


def _shares_012(hist: np.ndarray) -> dict:
    """{"0", "1", "2+"}: the shares of a `_count_012` histogram."""
    return dict(zip(("0", "1", "2+"), (hist / max(int(hist.sum()), 1)).tolist(), strict=True))


def _sim_attrs(attrs: dict) -> dict:
    """The simulator's episode attributes (motion, randomisation, ...), {} when absent or unreadable."""
    try:
        sim = json.loads(attrs.get(S.ATTR_SIM_ATTRS) or "{}")
    except (TypeError, ValueError):
        return {}
    return sim if isinstance(sim, dict) else {}


def dataset_stats(root: str | os.PathLike, verify: bool = True) -> dict:
    """Figures of a dataset folder, for all episodes and per split.

    Args:
        root: dataset folder (with manifest.json).
        verify: check every file's sha256 against the manifest first (reads every file once).

    Returns:
        {"root", "generate_args", "all": {...}, "train": {...}, "val": {...}, "test": {...}} where each split
        has: episodes, frames, clean/occluded episodes and frames, objects (episodes per tool),
        rotation_range_deg and translation_range_cm ({mean, min, max} over episodes of the largest
        displacement from frame 0), visible_fraction_hist (10 bins over [0, 1], frame counts), contact_rate
        (per finger: share of frames with a fingertip contact), force_norm_N ({mean, p99, max} of |f| over
        F/T joints and frames), force_axis_range_N (per-axis min and max), dropped_episodes, dropped_share,
        fingertips_in_contact_share ({"0", "1", "2+"}: share of frames with that many fingers' contact
        sensors on), tool_support (motions: episodes per motion source; weight_compensated: {mean, min, max}
        share of the tool's weight the simulator carries, the motion's own figure where it records one;
        guide_force_max_N / guide_torque_max_Nm: the bound of the guide's wrench on the tool when "guided" is
        used, else None; motion_external_force_max_N, motion_handover, tool_fingertips_share ({"0", "1",
        "2+"} of fingertips on the tool itself) and tool_fingertips_episodes: what motions such as "held"
        record in sim_attrs["motion"], else None / 0), hidden_windows (windows: runs of >= 30 frames with
        visible_fraction < 0.25, `hidden_windows`; episodes_with_windows; mean_frames, min_frames_seen,
        max_frames_seen of their lengths (None without any); hidden_frames and hidden_share: frames inside
        them, and their share of all frames; longest_hidden_run_frames: the longest run below 0.25 of any
        length; moving_occluder_episodes and scheduled_windows: episodes with the moving occluder of
        occluders="windows" and the windows it was scheduled for), max_penetration_mm.

    Raises:
        InputError: naming the file when the manifest or an episode is missing or invalid.
    """
    root = Path(root)
    manifest = io.check_manifest(root, checksums=verify)
    accs = {name: _Acc() for name in ("all", *S.SPLITS)}
    for e in manifest["episodes"]:
        with io.EpisodeReader(root / e["file"]) as r:
            attrs, low = r.attrs, r.lowdim()
        accs["all"].add(attrs, low)
        accs[e["split"]].add(attrs, low)
    return {"root": str(root), "generate_args": manifest.get("generate_args")} | {
        k: a.result() for k, a in accs.items()
    }


def format_stats(stats: dict) -> str:
    """Human-readable text of `dataset_stats`."""
    lines = [f"dataset {stats['root']}"]
    for split in ("all", *S.SPLITS):
        s = stats[split]
        if not s["episodes"]:
            continue
        r, t = s["rotation_range_deg"], s["translation_range_cm"]
        lines += [
            f"[{split}] {s['episodes']} episodes, {s['frames']} frames: {s['clean_episodes']} clean "
            f"({s['clean_frames']} frames), {s['occluded_episodes']} occluded "
            f"({s['occluded_frames']} frames); "
            f"objects {s['objects']}",
            f"  rotation from frame 0: mean {r['mean']:.1f} deg, min {r['min']:.1f}, max {r['max']:.1f}",
            f"  translation from frame 0: mean {t['mean']:.2f} cm, min {t['min']:.2f}, max {t['max']:.2f}",
            "  visible fraction histogram (0-1, 10 bins): "
            + " ".join(map(str, s["visible_fraction_hist"]["counts"])),
            "  contact rate per finger: " + ", ".join(f"{k} {v:.2f}" for k, v in s["contact_rate"].items()),
        ]
        f = s["force_norm_N"]
        if f["max"] is not None:
            lines.append(f"  force |f|: mean {f['mean']:.3f} N, p99 {f['p99']:.3f} N, max {f['max']:.3f} N")
        tips, sup = s["fingertips_in_contact_share"], s["tool_support"]
        lines.append(
            f"  fingertips in contact: none {tips['0']:.0%}, one {tips['1']:.0%}, "
            f"two or more {tips['2+']:.0%} of frames"
        )
        wc = sup["weight_compensated"]
        held = f"motion {sup['motions']}"
        if wc["mean"] is not None:
            held += (
                f"; tool weight carried by the simulator: mean {wc['mean']:.0%} "
                f"({wc['min']:.0%}-{wc['max']:.0%})"
            )
        if sup["guide_force_max_N"] is not None:
            held += (
                f"; guide wrench on the tool up to {sup['guide_force_max_N']:g} N, "
                f"{sup['guide_torque_max_Nm']:g} N m"
            )
        if sup["motion_external_force_max_N"] is not None:
            held += f"; external force on the tool after frame 0: {sup['motion_external_force_max_N']:g} N"
        ho = sup["motion_handover"]
        if ho:
            held += (
                f"; hand-over guide before frame 0 (not recorded): {ho.get('handover_s', 0.0):g} s, "
                f"<= {ho.get('handover_guide_force_max_N', 0.0):g} N, "
                f"{ho.get('handover_guide_torque_max_Nm', 0.0):g} N m"
            )
        lines.append("  " + held)
        tt = sup["tool_fingertips_share"]
        if tt is not None:
            lines.append(
                f"  fingertips on the tool itself ({sup['tool_fingertips_episodes']} episodes record it): "
                f"none {tt['0']:.1%}, one {tt['1']:.1%}, two or more {tt['2+']:.1%} of their frames"
            )
        hw = s["hidden_windows"]
        line = (
            f"  hidden windows (>= {hw['min_frames']} frames with visible fraction < {hw['visible_max']:g}): "
            f"{hw['windows']} in {hw['episodes_with_windows']} of {s['episodes']} episodes"
        )
        if hw["windows"]:
            line += (
                f", mean {hw['mean_frames']:.1f} frames ({hw['min_frames_seen']}-{hw['max_frames_seen']}), "
                f"{hw['hidden_share']:.1%} of frames inside them"
            )
        line += f"; longest run below {hw['visible_max']:g}: {hw['longest_hidden_run_frames']} frames"
        if hw["moving_occluder_episodes"]:
            line += (
                f"; the moving occluder scheduled {hw['scheduled_windows']} windows in "
                f"{hw['moving_occluder_episodes']} episodes"
            )
        lines.append(line)
        lines.append(
            f"  dropped episodes: {s['dropped_episodes']} ({s['dropped_share']:.0%}); "
            f"max penetration {s['max_penetration_mm']:.2f} mm"
        )
    return "\n".join(lines)
