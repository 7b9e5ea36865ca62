"""The experiment report: DIR/report.md, DIR/report.json and DIR/plots/*.png from the cached stage results.

Tables follow the paper: Table I (sequential tracking, models x occlusion ratio, mean ± std over training
seeds of position and angular error), the per-frame table with the best-to-worst ratio, the physically
occluded episodes, the haptic ablations, the attention shares; plots of drift, error versus occlusion and the
qualitative strips; with --with-manipulation, Table II (successes per episode of the fixed reorientation
policy by pose source and occlusion ratio) and the policy's noise-tolerance map with each tracker's mean
closed-loop pose error marked. Every stage's wall time, command and machine are listed.
"""

from __future__ import annotations

import json
import shlex
import sys
import time

import numpy as np

from kinefuse.fileio import atomic_write_json
from kinefuse.models.registry import display_name

METRICS = {
    "pos_cm": "Pos (cm)",
    "ang_deg": "Ang (deg)",
    "axis_deg": "Long axis (deg)",
    "roll_deg": "Roll (deg)",
    "add_cm": "ADD (cm)",
    "adds_cm": "ADD-S (cm)",
    "adds_auc": "ADD-S AUC (%)",
    "diverged_share": "diverged (share)",
    "diverged_share_axis": "diverged, long axis (share)",
}


def _ms(values) -> dict:
    v = np.asarray([x for x in values if x is not None], dtype=np.float64)
    return {"mean": float(v.mean()), "std": float(v.std()), "n": int(v.size)} if v.size else {"mean": None}


def _fmt(cell: dict, digits: int = 2) -> str:
    if cell.get("mean") is None:
        return "—"
    return f"{cell['mean']:.{digits}f} ± {cell['std']:.{digits}f}"


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def collect(exp) -> dict:
    """Aggregate per-seed results into mean ± std per model, mode, ratio and metric."""
    out = {"sequential": {}, "perframe": {}, "physical": {}, "ablation": {}, "attention": {}, "curves": {}}
    for enc in exp.encoders:
        per_seed = [exp.result(f"eval-{enc}-s{s}") for s in exp.seeds]
        for mode in ("sequential", "perframe"):
            ratios = [r for r in per_seed[0][mode] if all(r in ps[mode] for ps in per_seed)]
            out[mode][enc] = {
                r: {
                    m: _ms(ps[mode][r].get(m) for ps in per_seed)
                    for m in METRICS
                    if m in per_seed[0][mode][r]
                }
                for r in ratios
            }
        if per_seed[0].get("physical"):
            phys0 = per_seed[0]["physical"]["0.0"]
            out["physical"][enc] = {
                m: _ms(ps["physical"]["0.0"][m] for ps in per_seed) for m in METRICS if m in phys0
            }
        out["curves"][enc] = {
            r: {
                k: np.mean([ps["sequential"][r][k] for ps in per_seed], axis=0).tolist()
                for k in ("curve_pos_cm", "curve_ang_deg")
            }
            for r in per_seed[0]["sequential"]
        }
        if enc != "vonly":
            att = [exp.result(f"attention-{enc}-s{s}") for s in exp.seeds]
            out["attention"][enc] = {
                r: {h: np.mean([a[r][h] for a in att], axis=0).round(4).tolist() for h in ("trans", "rot")}
                for r in att[0]
            }
    if "kinefuse" in exp.encoders:
        abl = [exp.result(f"ablation-kinefuse-s{s}") for s in exp.seeds]
        out["ablation"] = {
            name: {
                r: {
                    m: _ms(a[name][r][m] for a in abl)
                    for m in ("pos_cm", "ang_deg", "axis_deg", "add_cm")
                    if m in abl[0][name][r]
                }
                for r in abl[0][name]
            }
            for name in abl[0]
        }
    if getattr(exp, "manipulation", False):
        out["manipulation"] = collect_manipulation(exp)
    return out


def collect_manipulation(exp) -> dict:
    """Table II cells (mean ± std over seeds of successes per episode), pose errors, the tolerance grid."""
    gt = exp.result("manip-gt")
    table = {"gt": {"0.0": {"mean": gt["successes_mean"], "std": gt["successes_std"], "n": len(gt["seeds"])}}}
    errors = {}
    for enc in exp.manip_encoders():
        per_seed = [exp.result(f"manip-{enc}-s{s}") for s in exp.seeds]
        ratios = list(per_seed[0])
        table[enc] = {r: _ms(ps[r]["successes_mean"] for ps in per_seed) for r in ratios}
        errors[enc] = {
            r: {
                k: _ms(ps[r][k] for ps in per_seed) for k in ("pose_error_cm", "pose_error_deg", "lost_share")
            }
            for r in ratios
        }
    return {
        "successes": table,
        "pose_errors": errors,
        "tolerance": exp.result("manip-tolerance"),
        "episodes_per_seed": exp.preset.manip_episodes,
        "max_steps": exp.preset.manip_max_steps,
        "policy": str(exp.policy),
    }


def _plots(exp, agg: dict) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plots = exp.out / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    made = []
    ratios = list(next(iter(agg["sequential"].values())).keys())
    r_drift = "0.3" if "0.3" in ratios else ratios[len(ratios) // 2]
    fig, axs = plt.subplots(1, 2, figsize=(10, 3.6))
    for enc, curves in agg["curves"].items():
        c = curves[r_drift]
        axs[0].plot(c["curve_pos_cm"], label=display_name(enc))
        axs[1].plot(c["curve_ang_deg"], label=display_name(enc))
    axs[0].set(
        xlabel="tracking step", ylabel="position error (cm)", title=f"drift at {float(r_drift):.0%} occlusion"
    )
    axs[1].set(
        xlabel="tracking step", ylabel="angular error (deg)", title=f"drift at {float(r_drift):.0%} occlusion"
    )
    axs[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(plots / "drift.png", dpi=110)
    plt.close(fig)
    made.append("plots/drift.png")
    fig, axs = plt.subplots(1, 2, figsize=(10, 3.6))
    x = [float(r) * 100 for r in ratios]
    for enc, per in agg["sequential"].items():
        for ax, m in zip(axs, ("pos_cm", "ang_deg"), strict=True):
            mean = np.array([per[r][m]["mean"] for r in ratios])
            std = np.array([per[r][m]["std"] for r in ratios])
            ax.errorbar(x, mean, yerr=std, capsize=3, marker="o", label=display_name(enc))
    axs[0].set(xlabel="synthetic occlusion (%)", ylabel="position error (cm)", title="sequential tracking")
    axs[1].set(xlabel="synthetic occlusion (%)", ylabel="angular error (deg)", title="sequential tracking")
    axs[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(plots / "error_vs_occlusion.png", dpi=110)
    plt.close(fig)
    made.append("plots/error_vs_occlusion.png")
    if "manipulation" in agg:
        from kinefuse.control.evaluate import plot_tolerance

        man = agg["manipulation"]
        points = {
            display_name(enc): (
                float(np.mean([c["pose_error_cm"]["mean"] for c in per.values()])),
                float(np.mean([c["pose_error_deg"]["mean"] for c in per.values()])),
            )
            for enc, per in man["pose_errors"].items()
        }
        plot_tolerance(man["tolerance"], plots / "manipulation_tolerance.png", points)
        made.append("plots/manipulation_tolerance.png")
    q = exp.out / "qualitative" / "strips.png"
    if q.is_file():
        (plots / "qualitative.png").write_bytes(q.read_bytes())
        made.append("plots/qualitative.png")
    return made


def write_report(exp) -> dict:
    """Write report.md, report.json and the plots; returns the report dictionary."""
    from kinefuse.experiment.findings import paper_findings

    agg = collect(exp)
    agg["findings"] = paper_findings(agg)
    plots = _plots(exp, agg)
    stages = {
        k: {"wall_s": v["wall_s"], "finished": v["finished"], "machine": v["machine"]["cpu"]}
        for k, v in exp.records.items()
        if isinstance(v, dict) and "wall_s" in v
    }
    command = " ".join(shlex.quote(a) for a in sys.argv)
    report = {
        "preset": exp.preset.to_dict(),
        "seeds": list(exp.seeds),
        "encoders": list(exp.encoders),
        "command": command,
        "machine": exp.records.get("machine"),
        "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "stages": stages,
        "results": agg,
        "plots": plots,
    }
    atomic_write_json(exp.out / "report.json", report)
    (exp.out / "report.md").write_text(render_markdown(report))
    return report


def render_markdown(report: dict) -> str:
    agg = report["results"]
    seq = agg["sequential"]
    ratios = list(next(iter(seq.values())).keys())
    rh = [f"{float(r):.0%}" for r in ratios]
    md = [f"# KineFuse experiment: preset `{report['preset']['name']}`", ""]
    md += [
        f"Command: `{report['command']}`  ",
        f"Machine: {report['machine']}  ",
        f"Seeds: {report['seeds']}; written {report['written']}.",
        "",
    ]
    md += ["## Table I — sequential open-loop tracking (mean ± std over seeds)", ""]
    md += [
        "Ang is the geodesic angle; the long-axis angle leaves out roll about the tool's axis, which a 64 px "
        "crop of a thin tool cannot observe, and Roll is that roll on its own.",
        "",
    ]
    rows = []
    for enc, per in seq.items():
        for m in ("pos_cm", "ang_deg", "axis_deg", "roll_deg", "diverged_share", "diverged_share_axis"):
            if m in per[ratios[0]]:
                rows.append(
                    [display_name(enc), METRICS[m]]
                    + [_fmt(per[r][m], 2 if m == "pos_cm" else 1) for r in ratios]
                )
    md += [_table(["Model", "Metric", *rh], rows), ""]
    md += ["### Further sequential metrics", ""]
    rows = []
    for enc, per in seq.items():
        for m in ("add_cm", "adds_cm", "adds_auc"):
            rows.append([display_name(enc), METRICS[m]] + [_fmt(per[r][m], 2) for r in ratios])
    md += [_table(["Model", "Metric", *rh], rows), ""]
    md += [
        "Divergence: an episode diverges once its position error passes 5 cm or its geodesic angle 45° "
        '("diverged"), or once its position passes 5 cm or its long-axis angle 45° ("diverged, long '
        'axis": roll left out, as above).',
        "",
    ]
    pf = agg["perframe"]
    md += ["## Per-frame refinement (ADD, cm; from hypotheses perturbed by 1–10°, 2–10 mm)", ""]
    rows = [[display_name(enc)] + [_fmt(per[r]["add_cm"], 3) for r in ratios] for enc, per in pf.items()]
    hyp = next((per["hypothesis"]["add_cm"] for per in pf.values() if "hypothesis" in per), None)
    if hyp is not None:  # the same hypotheses for every model: the bar a refiner has to beat
        rows.append(["(unrefined hypotheses)", _fmt(hyp, 3)] + ["" for _ in ratios[1:]])
    md += [_table(["Model", *rh], rows), ""]
    if all("axis_deg" in per[r] for per in pf.values() for r in ratios):
        md += ["Per-frame long-axis angle (deg):", ""]
        rows = [
            [display_name(enc)] + [_fmt(per[r]["axis_deg"], 2) for r in ratios] for enc, per in pf.items()
        ]
        hyp = next((per["hypothesis"].get("axis_deg") for per in pf.values() if "hypothesis" in per), None)
        if hyp is not None and hyp.get("mean") is not None:
            rows.append(["(unrefined hypotheses)", _fmt(hyp, 2)] + ["" for _ in ratios[1:]])
        md += [_table(["Model", *rh], rows), ""]
    means = {enc: float(np.mean([per[r]["add_cm"]["mean"] for r in ratios])) for enc, per in pf.items()}
    if len(means) > 1:
        best, worst = min(means, key=means.get), max(means, key=means.get)
        md += [
            f"Best-to-worst ratio of mean per-frame ADD across models: {means[worst] / means[best]:.2f}× "
            f"({display_name(worst)} / {display_name(best)}; the paper reports 1.12×).",
            "",
        ]
    if agg["physical"]:
        md += ["## Physically occluded held-out episodes (sequential, no synthetic occlusion)", ""]
        cols = [
            m
            for m in ("pos_cm", "ang_deg", "axis_deg", "roll_deg", "add_cm", "adds_auc")
            if all(m in per for per in agg["physical"].values())
        ]
        rows = [[display_name(enc)] + [_fmt(per[m], 2) for m in cols] for enc, per in agg["physical"].items()]
        md += [_table(["Model", *(METRICS[m] for m in cols)], rows), ""]
    if agg["ablation"]:
        ar = list(next(iter(agg["ablation"].values())).keys())
        md += [
            "## Haptic ablations at inference (KineFuse, sequential; pos cm / geodesic deg / long axis deg)",
            "",
        ]

        def cell(c: dict) -> str:
            axis = f" / {_fmt(c['axis_deg'], 1)}" if "axis_deg" in c else ""
            return f"{_fmt(c['pos_cm'])} / {_fmt(c['ang_deg'], 1)}{axis}"

        rows = [[name] + [cell(per[r]) for r in ar] for name, per in agg["ablation"].items()]
        if "vonly" in seq:
            rows.append(["V-only (reference)"] + [cell(seq["vonly"][r]) for r in ar if r in seq["vonly"]])
        md += [_table(["condition", *[f"{float(r):.0%}" for r in ar]], rows), ""]
    if agg["attention"]:
        md += ["## Attention on visual tokens per head (share of attention mass; the rest is haptic)", ""]
        rows = []
        for enc, per in agg["attention"].items():
            for head in ("trans", "rot"):
                cells = [" ".join(f"{h[0]:.2f}" for h in per[r][head]) for r in ratios]
                rows.append([display_name(enc), head, *cells])
        md += [_table(["Model", "head", *rh], rows), ""]
    if "manipulation" in agg:
        md += render_manipulation(agg["manipulation"], ratios)
    if agg.get("findings"):
        from kinefuse.experiment.findings import render_findings

        md += render_findings(agg["findings"])
    md += ["## Plots", ""] + [f"![{p}]({p})" for p in report["plots"]] + [""]
    md += ["## Stages", ""]
    rows = [[k, f"{v['wall_s']:.1f}", v["finished"], v["machine"]] for k, v in report["stages"].items()]
    total = sum(v["wall_s"] for v in report["stages"].values())
    md += [
        _table(["stage", "wall (s)", "finished", "machine"], rows),
        "",
        f"Total stage wall time: {total:.0f} s.",
        "",
    ]
    return "\n".join(md)


def render_manipulation(man: dict, ratios: list[str]) -> list[str]:
    """Markdown of Table II and the closed-loop pose errors."""
    rh = [f"{float(r):.0%}" for r in ratios]
    md = [
        "## Table II — downstream manipulation (successes per episode, mean ± std over seeds)",
        "",
        f"Policy `{man['policy']}` (PPO on ground-truth poses), {man['episodes_per_seed']} episodes of "
        f"{man['max_steps']} control steps per seed and cell; the same episodes for every pose source. "
        "A success: tip within 2 cm and axis within 15° of the target (docs/manipulation.md).",
        "",
    ]
    gt = man["successes"]["gt"]["0.0"]
    rows = [["GT", _fmt(gt)] + ["—" for _ in ratios[1:]]]
    for enc, per in man["successes"].items():
        if enc != "gt":
            rows.append([display_name(enc)] + [_fmt(per[r]) if r in per else "—" for r in ratios])
    md += [_table(["Pose source", *rh], rows), ""]
    md += [
        "Closed-loop pose error of the tracker that drove the policy (cm / deg, mean over the episode):",
        "",
    ]
    rows = [
        [display_name(enc)]
        + [f"{_fmt(per[r]['pose_error_cm'])} / {_fmt(per[r]['pose_error_deg'], 1)}" for r in ratios]
        for enc, per in man["pose_errors"].items()
    ]
    md += [_table(["Tracker", *rh], rows), ""]
    rows = [
        [display_name(enc)] + [f"{per[r]['lost_share']['mean']:.0%}" for r in ratios]
        for enc, per in man["pose_errors"].items()
    ]
    md += ["Share of episodes in which the tool was lost (dropped):", "", _table(["Tracker", *rh], rows), ""]
    return md


def load_report(path) -> dict:
    return json.loads(open(path).read())
