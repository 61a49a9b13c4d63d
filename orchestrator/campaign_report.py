"""A campaign's report, re-scored from the stored residual series (no rerun): per residual
(the observer's against FDI, the auxiliary one against covert attacks), noise level and
detector, the ROC curve (detections within the delay bound vs false alarms per hour), the AUC
(over the fraction of attack-free robot-runs with a false alarm), the detection delay against
the false-alarm rate and against the attack magnitude; ``report.md``, ``report.json`` and the
figures as PNG (150 dpi) and SVG."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from formation_law.detectors import DETECTORS

from . import scoring
from .campaign_run import read_table

TARGET = {"obs": "fdi", "aux": "covert"}
TITLE = {"obs": "observer residual, FDI attacks", "aux": "auxiliary residual, covert attacks"}


def _entries(out: Path, rows: list, kind: str, cfg: scoring.ScoreConfig):
    """Per detector the sweep entries of every robot-run, and the attacked entries' magnitudes."""
    import pyarrow.parquet as pq

    by_run: dict = {}
    for r in rows:
        if r["status"] == "ok" and r["attack"] in ("none", TARGET[kind]):
            by_run.setdefault(r["run_id"], []).append(r)
    ent = {d: [] for d in DETECTORS}
    mags = []
    for rid, rrows in sorted(by_run.items()):
        tab = pq.read_table(out / "series" / f"{rid}.parquet")
        t = tab.column("time").to_numpy()
        first = rrows[0]
        onset = None if first["attack"] == "none" else float(first["onset"])
        for r in rrows:
            n = scoring.KINDS[kind][1]
            res = np.column_stack([tab.column(f"{r['robot']}.{kind}[{i}]").to_numpy() for i in range(1, n + 1)])
            arm = r[f"{kind}_arm"]
            stats = scoring.statistics(t, res, arm, cfg)
            mon_from, clean_until, _ = scoring.window(t, arm, onset, cfg)
            attacked = onset if first["attack"] != "none" and r["robot"] == first["attack_robot"] else None
            for d in DETECTORS:
                ent[d].append((t, stats[d], mon_from, clean_until, attacked, cfg.delay_bound))
            if attacked is not None:
                mags.append(float(first["magnitude"]))
    return ent, np.array(mags)


def analyse(out: Path, max_fa_per_hour: float = 1.0) -> dict:
    table = read_table(out)
    rows = table.to_pylist()
    camp = json.loads((out / "campaign.json").read_text()) if (out / "campaign.json").is_file() else {}
    from .campaign import load_campaign

    c = load_campaign(out / "campaign.toml")
    cfg = scoring.ScoreConfig(**c.score)
    arms = {"obs": c.base.detector.arm_time, "aux": c.base.aux_detector.arm_time}
    for r in rows:
        r["obs_arm"], r["aux_arm"] = arms["obs"], arms["aux"]
    result = {"campaign": c.name, "totals": camp, "rows": len(rows), "failed_runs": len(
        {r["run_id"] for r in rows if r["status"] != "ok"}), "max_fa_per_hour": max_fa_per_hour, "kinds": {}}
    curves = {}
    for kind in ("obs", "aux"):
        levels = sorted({r["noise"] for r in rows if r["status"] == "ok"})
        result["kinds"][kind] = []
        for level in levels:
            ent, mags = _entries(out, [r for r in rows if r["noise"] == level], kind, cfg)
            if not ent["norm"] or not any(e[4] is not None for e in ent["norm"]):
                continue
            for d in DETECTORS:
                vals = [e[1][(e[0] >= e[2])] for e in ent[d]]
                curve = scoring.sweep(ent[d], scoring.grid_for(vals))
                op = scoring.operating_point(curve, max_fa_per_hour)
                curves[(kind, level, d)] = (curve, mags)
                result["kinds"][kind].append({"noise": level, "detector": d, "auc": scoring.auc(curve["fpr"],
                                                                                                 curve["tpr"]),
                                              **op, "hours": curve["hours"], "clean_runs": curve["clean_runs"],
                                              "attacked_runs": curve["attacked_runs"]})
    return result, curves


def _figures(out: Path, result, curves) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    styles = {"norm": "-", "chi2": "--", "cusum": ":"}
    for kind in ("obs", "aux"):
        levels = sorted({lv for (k, lv, _) in curves if k == kind})
        if not levels:
            continue
        fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
        colors = plt.cm.viridis(np.linspace(0, 0.85, len(levels)))
        for lv, col in zip(levels, colors):
            for d in DETECTORS:
                curve, mags = curves[(kind, lv, d)]
                fa = curve["fa_per_hour"]
                axes[0].plot(fa, curve["tpr"], styles[d], color=col, label=f"{d}, noise {lv:g}")
                med = np.array([np.nanmedian(c) if np.isfinite(c).any() else np.nan for c in curve["delays"].T])
                axes[1].plot(fa, med, styles[d], color=col)
                op = scoring.operating_point(curve, result["max_fa_per_hour"])
                if op["threshold"] is not None and len(mags):
                    i = int(np.nonzero(curve["grid"] == op["threshold"])[0][0])
                    m_u = np.unique(mags)
                    dm = [np.nanmedian(curve["delays"][mags == m, i]) if np.isfinite(curve["delays"][mags == m, i]
                                                                                      ).any() else np.nan for m in m_u]
                    axes[2].plot(m_u, dm, styles[d] + "o", color=col)
        for ax in axes[:2]:
            ax.set_xscale("symlog", linthresh=0.1)
            ax.set_xlabel("false alarms per hour of attack-free operation")
            ax.axvline(result["max_fa_per_hour"], color="grey", lw=0.8)
            ax.grid(True, which="both", alpha=0.3)
        axes[0].set_ylabel("detected within bound (fraction of attacked robot-runs)")
        axes[1].set_ylabel("median detection delay [s]")
        axes[2].set_xlabel("attack magnitude (factor on the profile)")
        axes[2].set_ylabel(f"median delay [s] at <= {result['max_fa_per_hour']:g} false alarm/h")
        axes[2].grid(True, alpha=0.3)
        axes[0].legend(fontsize=7, ncol=2)
        fig.suptitle(f"{result['campaign']}: {TITLE[kind]}")
        fig.tight_layout()
        for ext in ("png", "svg"):
            f = out / f"roc_{kind}.{ext}"
            fig.savefig(f, dpi=150)
            files.append(f)
        plt.close(fig)
    return files


def write_report(out: Path, max_fa_per_hour: float = 1.0) -> Path:
    out = Path(out)
    result, curves = analyse(out, max_fa_per_hour)
    files = _figures(out, result, curves)
    (out / "report.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    lines = [f"# Campaign {result['campaign']}", "",
             f"{result['rows']} rows (runs x robots), {result['failed_runs']} failed runs. Detection: the statistic "
             f"crosses its threshold within the delay bound after the onset; false alarms: crossings in the "
             f"attack-free time after calibration. Operating point: the lowest threshold with at most "
             f"{max_fa_per_hour:g} false alarm per hour.", ""]
    for kind, entries in result["kinds"].items():
        if not entries:
            continue
        lines += [f"## {TITLE[kind]}", "", f"![ROC](roc_{kind}.png)", "",
                  "| noise | detector | AUC | detected at op. point | median delay [s] | threshold | "
                  "false alarms/h | attack-free hours | attacked |", "|---|---|---|---|---|---|---|---|---|"]
        for e in entries:
            def f(x, fmt):
                return "-" if x is None else format(x, fmt)
            lines.append(f"| {e['noise']:g} | {e['detector']} | {e['auc']:.3f} | {f(e['tpr'], '.3f')} | "
                         f"{f(e['median_delay'], '.3f')} | {f(e['threshold'], '.4g')} | {f(e['fa_per_hour'], '.2f')}"
                         f" | {e['hours']:.2f} | {e['attacked_runs']} |")
        lines.append("")
    lines += ["Figures: " + ", ".join(p.name for p in files), ""]
    (out / "report.md").write_text("\n".join(lines))
    from .report_html import write_html

    write_html(out / "report.md")
    return out / "report.md"
