"""Measure the tracker's confidence, registration and recovery on held-out episodes (docs/tracking.md).

    kinefuse measure RUN --data DATASET [--split test] [--episodes 4] [--frames 60]
        [--occlusion 0 0.5] [--json OUT.json]

- score: each episode tracked open loop (recovery off) from the truth, a seeded perturbation injected every
  `INJECT_EVERY` frames (up to 60 deg, 8 cm) so that some updates are lost; per update the score against the
  true error: AUROC of the score for "good" (position <= 2 cm and long-axis angle <= 20 deg) against "lost",
  and the precision and recall of status "lost" (against the same 2 cm / 20 deg, and the issue's 5 cm /
  45 deg).
- registration: `reset(None)` and one update on frames 0, 30, 60, ...: success = within 2 cm and 20 deg and
  ADD-S <= 10 % of the tool's diameter; wall time per registration.
- recovery: tracked from the truth, at frame `INJECT_AT` the estimate is set 5 cm / 45 deg (and 10 cm / 90
  deg) off; with and without recovery: share of episodes whose loss was flagged ("lost", or "recovered") on
  that frame, share back within 2 cm / 20 deg within 5 frames, mean errors afterwards.

    kinefuse measure RUN --data DATASET --split val --carry [--episodes 40]

- carry (alone): what the Tracker's `hand_motion` assumes, on the true poses. From every 5th frame's true
  pose, the tool carried H frames on (H in `CARRY_HORIZONS`) by the fingertips' rigid motion between
  consecutive frames (`kinefuse.track.tracker.hand_motion`), and held still instead; per horizon the mean
  and 90th-percentile position and long-axis errors against the true pose H frames later, and the share
  past the divergence bound (5 cm or 45 deg). No network runs: the run gives the tool.
"""

from __future__ import annotations

import json
import time
import warnings
from itertools import islice
from pathlib import Path

import numpy as np
import torch

INJECT_EVERY = 5
INJECT_AT = 10
BACK_WITHIN = 5  # frames
LOSSES = ((45.0, 0.05), (90.0, 0.10))  # injected losses (deg, m)
CARRY_HORIZONS = (5, 10, 20, 40)  # frames
CARRY_EVERY = 5  # frames between start poses


def _frames(ep: dict, k: int, ratio: float, n: int) -> list[dict]:
    from kinefuse.data.augment import EVAL_SEED, occluded_frames
    from kinefuse.data.dataset import episode_frames

    return list(occluded_frames(islice(episode_frames(Path(ep["path"])), n), ratio, EVAL_SEED, k))


def _errors(T, G, tool):
    from kinefuse.geometry.metrics import adds_cm, axis_error_deg, position_error_cm

    T, G = np.asarray(T).reshape(-1, 4, 4), np.asarray(G).reshape(-1, 4, 4)
    return (
        position_error_cm(T, G),
        axis_error_deg(T, G, tool.axis),
        adds_cm(T, G, tool.model_points),
    )


def _off(G: np.ndarray, rot_deg, trans_m, seed: int) -> np.ndarray:
    from kinefuse.geometry.se3 import perturb_pose

    g = torch.Generator().manual_seed(seed)
    T = perturb_pose(torch.as_tensor(G), rot_deg, trans_m, g).numpy()
    T[2, 3] = max(T[2, 3], 0.05)
    return T


def _pr(flag: np.ndarray, truth: np.ndarray) -> dict:
    tp = int(np.sum(flag & truth))
    return {
        "precision": tp / max(int(flag.sum()), 1) if flag.any() else float("nan"),
        "recall": tp / max(int(truth.sum()), 1) if truth.any() else float("nan"),
    }


def measure(run, data, split="test", episodes=4, frames=60, occlusion=(0.0, 0.5), log=print) -> dict:
    from kinefuse.data.dataset import FrameDataset
    from kinefuse.data.io import EpisodeReader
    from kinefuse.models.checkpoint import load_run
    from kinefuse.objects import config_tool
    from kinefuse.track.confidence import LOST_AXIS_DEG, LOST_POS_CM, auroc, load_calibration
    from kinefuse.track.config import TrackerConfig
    from kinefuse.track.pretrained import pretrained
    from kinefuse.track.tracker import Tracker
    from kinefuse.tracktools.offline import record_of

    run = pretrained(str(run))
    model, config = load_run(run)
    tool = config_tool(config, f"{run}/config.json")
    cal = load_calibration(run)
    eps = FrameDataset(data, split=split).episodes[:episodes]
    out = {"run": str(run), "calibration": cal.source, "data": str(data), "split": split, "by_occlusion": {}}

    def tracker(ep, recovery):
        with EpisodeReader(ep["path"]) as r:
            K, Tcp = r.K, r.T_cam_palm
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return Tracker(
                model, tool, K=K, T_cam_palm=Tcp, calibration=cal, config=TrackerConfig(recovery=recovery)
            )

    for ratio in occlusion:
        res: dict = {}
        # 1. score against the true error
        S, P, A, st = [], [], [], []
        for k, ep in enumerate(eps):
            fr = _frames(ep, k, ratio, frames)
            trk = tracker(ep, recovery=False)
            trk.reset(fr[0]["T_cam_obj"])
            for t, f in enumerate(fr):
                if t and t % INJECT_EVERY == 0:
                    rng = np.random.default_rng(1000 * k + t)
                    mag = rng.uniform(0, 1)
                    trk.T = _off(f["T_cam_obj"], (0, 60 * mag + 1e-3), (0, 0.08 * mag + 1e-4), 1000 * k + t)
                o = trk.update(f["rgb"], f["depth"], record_of(f), t / 30)
                p, a, _ = _errors(o.T_cam_obj, f["T_cam_obj"], trk.tool)
                S.append(o.score), P.append(p[0]), A.append(a[0]), st.append(o.status)
        S, P, A, st = np.array(S), np.array(P), np.array(A), np.array(st)
        good = (P <= LOST_POS_CM) & (A <= LOST_AXIS_DEG)
        div = (P > 5.0) | (A > 45.0)
        res["score"] = {
            "updates": len(S),
            "lost_share": float(np.mean(~good)),
            "auroc_2cm_20deg": auroc(S[good], S[~good]),
            "auroc_5cm_45deg": auroc(S[~div], S[div]),
            "status_lost_vs_2cm_20deg": _pr(st == "lost", ~good),
            "status_lost_vs_5cm_45deg": _pr(st == "lost", div),
            "status_ok_good_share": float(good[st == "ok"].mean()) if np.any(st == "ok") else float("nan"),
            "status_counts": {s: int(np.sum(st == s)) for s in ("ok", "uncertain", "lost")},
        }
        # 2. registration
        ok, ms, adds, axis = [], [], [], []
        for k, ep in enumerate(eps):
            fr = _frames(ep, k, ratio, frames)
            for t in range(0, len(fr), 30):
                trk = tracker(ep, recovery=False)
                trk.reset(None)
                f = fr[t]
                t0 = time.perf_counter()
                o = trk.update(f["rgb"], f["depth"], record_of(f), 0.0)
                ms.append((time.perf_counter() - t0) * 1e3)
                p, a, d = _errors(o.T_cam_obj, f["T_cam_obj"], trk.tool)
                adds.append(d[0])
                axis.append(a[0])
                ok.append(p[0] <= LOST_POS_CM and a[0] <= LOST_AXIS_DEG and d[0] <= 10 * trk.tool.diameter)
        res["registration"] = {
            "n": len(ok),
            "success": float(np.mean(ok)),
            "adds_cm_median": float(np.median(adds)),
            "flipped_share": float(np.mean(np.array(axis) > 150.0)),  # end for end
            "ms_mean": float(np.mean(ms)),
            "ms_max": float(np.max(ms)),
        }
        # 3. recovery after an injected loss (5 cm, 45 deg)
        for (deg, m), recovery in [(x, r) for x in LOSSES for r in (True, False)]:
            back, after_p, after_a, lost_flag = [], [], [], []
            for k, ep in enumerate(eps):
                fr = _frames(ep, k, ratio, frames)
                trk = tracker(ep, recovery=recovery)
                trk.reset(fr[0]["T_cam_obj"])
                errs, flagged = [], False
                for t, f in enumerate(fr):
                    if t == INJECT_AT:
                        trk.T = _off(f["T_cam_obj"], (deg, deg), (m, m), k)
                    o = trk.update(f["rgb"], f["depth"], record_of(f), t / 30)
                    if t >= INJECT_AT:
                        p, a, _ = _errors(o.T_cam_obj, f["T_cam_obj"], trk.tool)
                        errs.append((p[0], a[0]))
                        flagged |= t == INJECT_AT and (o.status == "lost" or o.note == "recovered")
                e = np.array(errs)
                okf = (e[:, 0] <= LOST_POS_CM) & (e[:, 1] <= LOST_AXIS_DEG)
                back.append(bool(okf[:BACK_WITHIN].any()))
                after_p.append(e[:, 0].mean())
                after_a.append(e[:, 1].mean())
                lost_flag.append(flagged)
            res[f"loss_{m * 100:g}cm_{deg:g}deg_recovery_{'on' if recovery else 'off'}"] = {
                "n": len(back),
                "loss_flagged_share": float(np.mean(lost_flag)),
                f"back_within_{BACK_WITHIN}_frames": float(np.mean(back)),
                "pos_cm_after": float(np.mean(after_p)),
                "axis_deg_after": float(np.mean(after_a)),
            }
        out["by_occlusion"][f"{ratio:.1f}"] = res
        log(f"occlusion {ratio:.1f}: {json.dumps(res)}")
    return out


def carry(run, data, split="val", episodes=40, log=print) -> dict:
    """The true pose carried by the fingertips' motion against held still (module docstring: carry).

    Returns:
        {"episodes", "horizons": {H: {"carried"|"held": {pos_cm, pos_cm_p90, axis_deg, axis_deg_p90,
        diverged_share, n}}}}.
    """
    from kinefuse.data.dataset import FrameDataset
    from kinefuse.data.io import EpisodeReader, episodes_hand
    from kinefuse.geometry.metrics import axis_error_deg, position_error_cm
    from kinefuse.models.checkpoint import load_run
    from kinefuse.objects import config_tool
    from kinefuse.track.handcheck import fingertips_cam
    from kinefuse.track.pretrained import pretrained
    from kinefuse.track.tracker import hand_motion

    run_dir = pretrained(str(run))
    _, config = load_run(run_dir)
    tool = config_tool(config, f"{run_dir}/config.json")
    eps = FrameDataset(data, split=split).episodes[:episodes]
    hand = episodes_hand(eps)
    errs: dict[int, dict[str, list]] = {h: {"carried": [], "held": [], "truth": []} for h in CARRY_HORIZONS}
    for ep in eps:
        with EpisodeReader(Path(ep["path"])) as r:
            low, T_cam_palm = r.lowdim(), r.T_cam_palm
        G, q = low["T_cam_obj"], low["joint_pos"]
        tips = [fingertips_cam(hand, qi, T_cam_palm) for qi in q]
        steps = [hand_motion(a, b) for a, b in zip(tips[:-1], tips[1:], strict=True)]
        for h in CARRY_HORIZONS:
            for t0 in range(0, len(G) - h, CARRY_EVERY):
                T = G[t0]
                for M in steps[t0 : t0 + h]:
                    T = M @ T
                errs[h]["carried"].append(T)
                errs[h]["held"].append(G[t0])
                errs[h]["truth"].append(G[t0 + h])
    out = {"episodes": len(eps), "horizons": {}}
    for h, e in errs.items():
        truth = e.pop("truth")
        if not truth:  # episodes shorter than the horizon
            continue
        truth = np.stack(truth)
        row = {}
        for k, T in e.items():
            pos = position_error_cm(np.stack(T), truth)
            ax = axis_error_deg(np.stack(T), truth, tool.axis)
            row[k] = {
                "pos_cm": float(pos.mean()),
                "pos_cm_p90": float(np.percentile(pos, 90)),
                "axis_deg": float(ax.mean()),
                "axis_deg_p90": float(np.percentile(ax, 90)),
                "diverged_share": float(np.mean((pos > 5.0) | (ax > 45.0))),
                "n": int(len(pos)),
            }
            m = row[k]
            log(
                f"{h:3d} frames, {k:7s}: position {m['pos_cm']:.2f} cm (p90 {m['pos_cm_p90']:.2f}), "
                f"long axis {m['axis_deg']:.1f} deg (p90 {m['axis_deg_p90']:.1f}), "
                f"past 5 cm / 45 deg {m['diverged_share']:.3f} (n {m['n']})"
            )
        out["horizons"][str(h)] = row
    return out
