"""The paper's headline findings, each tested against an experiment's aggregated results by a rule fixed
before the results were seen (so the verdicts cannot be tuned toward the paper).

Each finding gives the paper's figure, ours (means over seeds; "spread" is the mean over occlusion levels of
the standard deviation over seeds), a verdict "supported" / "partly" / "not" / "untested" (the results lack
what it needs), and the rule that decided it. Sequential figures are means over the occlusion levels, as the
paper's 4.04 and 8.11 cm are. "Better" means a lower mean by more than the larger of the two spreads.
"""

from __future__ import annotations

import numpy as np

# finger-level tokens (the paper's "finger" encoders) and the others it compares them with
FINGER_LEVEL = ("finger_mlp", "kinefuse")
NOT_FINGER_LEVEL = ("naive", "joint16")
PERFRAME_SMALL = 1.25  # best-to-worst per-frame ADD ratio at most this: "small" (paper 1.12x); 1.5: partly
ZEROED_CLOSE = 0.2  # zeroed haptics within this share of the full model: "close"
TRANS_VISION = 0.9  # every translation head's visual share at least this: "translation is vision"
ROT_MIX = (0.6, 0.9)  # a rotation head whose visual share lies here mixes in haptics (paper: 0.75)
RANK_STRONG = -0.7  # Spearman rank correlation of tracking error with task success: "strong"
MIN_TRACKERS = 4  # a rank correlation over fewer trackers says little


def _mean_over(per: dict, metric: str, ratios=None) -> tuple[float, float] | None:
    """(mean over ratios of the seed mean, mean over ratios of the seed std) of one model's metric."""
    keys = [r for r in per if r != "hypothesis" and (ratios is None or r in ratios)]
    cells = [per[r][metric] for r in keys if metric in per[r] and per[r][metric].get("mean") is not None]
    if not cells:
        return None
    return float(np.mean([c["mean"] for c in cells])), float(np.mean([c.get("std", 0.0) for c in cells]))


def _better(a: tuple[float, float], b: tuple[float, float]) -> bool:
    """a's mean is lower than b's by more than the larger spread."""
    return b[0] - a[0] > max(a[1], b[1])


def _spearman(x: list[float], y: list[float]) -> float:
    rx, ry = np.argsort(np.argsort(x)), np.argsort(np.argsort(y))
    if np.std(rx) == 0 or np.std(ry) == 0:
        return 0.0
    return float(np.corrcoef(rx, ry)[0, 1])


def paper_findings(results: dict) -> list[dict]:
    """The findings (module docstring) of an experiment's `report["results"]`."""
    seq, pf = results.get("sequential", {}), results.get("perframe", {})
    perframe, means = _perframe_small(pf)
    out = [
        perframe,
        _sequential_amplifies(seq, means),
        _zeroed_haptics(results, seq),
        _attention_gating(results),
        _finger_tokens(seq),
        _tracking_success(results, seq),
    ]
    for f in out:
        f.setdefault("ours", "-")
        f.setdefault("verdict", "untested")
    return out


def _perframe_small(pf: dict) -> tuple[dict, dict]:
    """Finding 1: the per-frame differences between the models are small. Returns it and each model's
    (mean, spread) per-frame ADD (finding 2 compares with them)."""
    means = {e: _mean_over(p, "add_cm") for e, p in pf.items()}
    means = {e: m for e, m in means.items() if m is not None}
    f = {"finding": "Per-frame differences between models are small", "paper": "1.12x best-to-worst ADD"}
    if len(means) > 1:
        ratio = max(m[0] for m in means.values()) / min(m[0] for m in means.values())
        f["ours"] = f"{ratio:.2f}x best-to-worst per-frame ADD"
        f["verdict"] = "supported" if ratio <= PERFRAME_SMALL else "partly" if ratio <= 1.5 else "not"
    f["rule"] = f"ratio <= {PERFRAME_SMALL}: supported; <= 1.5: partly"
    return f, means


def _sequential_amplifies(seq: dict, means: dict) -> dict:
    """Finding 2: sequential tracking amplifies them: KineFuse well ahead of V-only."""
    f = {
        "finding": "Sequential tracking amplifies the differences",
        "paper": "position 4.04 (KineFuse) vs 8.11 cm (V-only): 2.0x, against 1.12x per frame",
    }
    if {"kinefuse", "vonly"} <= seq.keys() and {"kinefuse", "vonly"} <= means.keys():
        k, v = _mean_over(seq["kinefuse"], "pos_cm"), _mean_over(seq["vonly"], "pos_cm")
        seq_ratio, pf_ratio = v[0] / k[0], means["vonly"][0] / means["kinefuse"][0]
        f["ours"] = (
            f"position {k[0]:.2f} ± {k[1]:.2f} vs {v[0]:.2f} ± {v[1]:.2f} cm: {seq_ratio:.2f}x, against "
            f"{pf_ratio:.2f}x per frame"
        )
        if _better(k, v) and seq_ratio > pf_ratio:
            f["verdict"] = "supported"
        elif k[0] < v[0]:
            f["verdict"] = "partly"
        else:
            f["verdict"] = "not"
    f["rule"] = (
        "KineFuse better than V-only beyond the spread and the sequential ratio above the per-frame one: "
        "supported; KineFuse lower but not both: partly"
    )
    return f


def _zeroed_haptics(results: dict, seq: dict) -> dict:
    """Finding 3: zeroed haptics: close to the full model, yet better than V-only."""
    abl = results.get("ablation", {})
    f = {
        "finding": "KineFuse with every haptic input zeroed stays close to the full model and beats V-only",
        "paper": "2.3x better than V-only",
    }
    if {"full", "zero_all"} <= abl.keys() and "vonly" in seq:
        ratios = list(abl["full"])
        full, zero = _mean_over(abl["full"], "pos_cm"), _mean_over(abl["zero_all"], "pos_cm")
        v = _mean_over(seq["vonly"], "pos_cm", ratios)
        close = abs(zero[0] - full[0]) <= ZEROED_CLOSE * full[0]
        beats = _better(zero, v)
        f["ours"] = (
            f"position {zero[0]:.2f} ± {zero[1]:.2f} (zeroed) vs {full[0]:.2f} ± {full[1]:.2f} (full) vs "
            f"{v[0]:.2f} ± {v[1]:.2f} cm (V-only) at {', '.join(f'{float(r):.0%}' for r in ratios)}: "
            f"{v[0] / zero[0]:.2f}x better than V-only"
        )
        f["verdict"] = "supported" if close and beats else "partly" if close or beats else "not"
    f["rule"] = (
        f"zeroed within {ZEROED_CLOSE:.0%} of full and better than V-only beyond the spread; one: partly"
    )
    return f


def _attention_gating(results: dict) -> dict:
    """Finding 4: attention gating."""
    att = results.get("attention", {}).get("kinefuse")
    f = {
        "finding": "Attention gating: translation reads vision, a rotation head mixes in haptics",
        "paper": "translation 100 % vision; one rotation head 75 / 25 vision / haptic",
    }
    if att:
        trans = np.mean([[h[0] for h in att[r]["trans"]] for r in att], axis=0)
        rot = np.mean([[h[0] for h in att[r]["rot"]] for r in att], axis=0)
        t_ok = bool(np.all(trans >= TRANS_VISION))
        r_ok = bool(np.any((rot >= ROT_MIX[0]) & (rot <= ROT_MIX[1])))
        f["ours"] = (
            f"visual share per head, mean over occlusion levels: translation "
            f"{' '.join(f'{x:.2f}' for x in trans)}; rotation {' '.join(f'{x:.2f}' for x in rot)}"
        )
        f["verdict"] = "supported" if t_ok and r_ok else "partly" if r_ok else "not"
    f["rule"] = (
        f"every translation head >= {TRANS_VISION:.0%} vision and a rotation head between "
        f"{ROT_MIX[0]:.0%} and {ROT_MIX[1]:.0%}; only the rotation head: partly (no head mixing in haptics "
        "is no gating)"
    )
    return f


def _finger_tokens(seq: dict) -> dict:
    """Finding 5: finger-level tokens beat flat and joint-level ones."""
    f = {
        "finding": "Finger-level tokens beat flat and joint-level ones",
        "paper": "FingerMLP and KineFuse ahead of Naive and 16-token",
    }
    if set(FINGER_LEVEL + NOT_FINGER_LEVEL) <= seq.keys():
        m = {e: _mean_over(seq[e], "pos_cm") for e in FINGER_LEVEL + NOT_FINGER_LEVEL}
        wins = [_better(m[a], m[b]) for a in FINGER_LEVEL for b in NOT_FINGER_LEVEL]
        f["ours"] = (
            "sequential position: " + ", ".join(f"{e} {m[e][0]:.2f} ± {m[e][1]:.2f}" for e in m) + " cm"
        )
        f["verdict"] = "supported" if all(wins) else "partly" if any(wins) else "not"
    f["rule"] = "each finger-level model better than each other one beyond the spread; some of those: partly"
    return f


def _tracking_success(results: dict, seq: dict) -> dict:
    """Finding 6: better tracking gives more task success."""
    man = results.get("manipulation")
    f = {
        "finding": "Better tracking gives more task success (Table II)",
        "paper": "KineFuse 4.61 vs GT 21.25 successes; differences up to 15x",
    }
    if man and len(man["successes"]) > 2:
        gt = man["successes"]["gt"]["0.0"]["mean"]
        encs = [e for e in man["successes"] if e != "gt" and e in seq]
        succ = {
            e: float(np.mean([c["mean"] for c in man["successes"][e].values() if c.get("mean") is not None]))
            for e in encs
        }
        err = {e: _mean_over(seq[e], "pos_cm")[0] for e in encs}
        rho = _spearman([err[e] for e in encs], [succ[e] for e in encs])
        best = max(succ.values())
        spread = max(succ.values()) / max(min(succ.values()), 1e-9)
        f["ours"] = (
            f"GT {gt:.2f}; " + ", ".join(f"{e} {succ[e]:.2f}" for e in encs) + f" successes (mean over "
            f"occlusion levels); rank correlation of tracking error with success {rho:+.2f}; best-to-worst "
            f"{spread:.1f}x"
        )
        top = gt >= best
        strong = rho <= RANK_STRONG and len(encs) >= MIN_TRACKERS
        f["verdict"] = "supported" if strong and top else "partly" if rho < 0 or top else "not"
    f["rule"] = (
        f"Spearman rho of sequential position error with successes <= {RANK_STRONG} over at least "
        f"{MIN_TRACKERS} trackers and GT highest: supported; rho < 0 or GT highest: partly"
    )
    return f


def render_findings(findings: list[dict]) -> list[str]:
    """Markdown lines of the findings table."""
    md = [
        "## The paper's findings, tested",
        "",
        "Each verdict comes from a rule fixed before the results (kinefuse.experiment.findings).",
        "",
        "| finding | paper | ours | verdict | rule |",
        "| --- | --- | --- | --- | --- |",
    ]
    md += [
        f"| {f['finding']} | {f['paper']} | {f['ours']} | **{f['verdict']}** | {f['rule']} |"
        for f in findings
    ]
    return md + [""]
