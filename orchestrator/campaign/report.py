"""A campaign's report, re-scored from the stored series (no rerun) with the table's own
scoring path (:func:`orchestrator.campaign.execute.score_robot`), the thresholds set again from
the calibration runs' series. Per residual (the observer's against FDI, the auxiliary one
against covert attacks), noise level and detector:

- the attack-free hours, the false alarms counted at the design threshold and the one-sided
  95 % upper bound on their rate (Poisson), and whether it supports the design rate;
- the ROC curve (detected within the delay bound against false alarms per hour, the threshold
  swept as a factor on each robot's design threshold), its AUC over the fraction of
  attack-free robot-runs with a false alarm, the detection probability and median delay at the
  design threshold, per attack magnitude, and the magnitude below which detection is no
  longer certain (probability < 0.9);

``report.md``, ``report.json`` and the figures as PNG (150 dpi), SVG and JSON (what they show).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cosim_core.errors import FormationError
from formation_law import thresholds as th
from orchestrator.campaign import scoring
from orchestrator.campaign.execute import arms, calibrate_models, kind_series, read_table, score_robot

TARGET = {"obs": "fdi", "aux": "covert"}
TITLE = {"obs": "observer residual, FDI attacks", "aux": "auxiliary residual, covert attacks"}
CURVES = ("norm", "chi2", "cusum")  # statistics with an ROC curve (thesis: a point on norm's)
COLOR = {"thesis": "#d62728", "norm": "#1f77b4", "chi2": "#2ca02c", "cusum": "#9467bd"}
PD_CERTAIN = 0.9


def _entries(out: Path, rows: list, kind: str, arm: float, models: dict, cfg):
    """Per detector the sweep entries (statistic / design threshold) of every robot-run of the
    kind's target attack or none, the attacked entries' magnitudes, and the rows re-scored."""
    import pyarrow.parquet as pq

    by_run: dict = {}
    for r in rows:
        if r["status"] == "ok" and r["attack"] in ("none", TARGET[kind]):
            by_run.setdefault(r["run_id"], []).append(r)
    ent = {d: [] for d in scoring.DETECTORS}
    mags, rescored = [], []
    for rid, rrows in sorted(by_run.items()):
        tab = pq.read_table(out / "series" / f"{rid}.parquet")
        run = {"attack": rrows[0]["attack"], "onset": rrows[0]["onset"], "robot": rrows[0]["attack_robot"]}
        clean = run["attack"] == "none"
        for r in rrows:
            model = models[(r["robot"], kind)]
            rescored.append((r, score_robot(tab, r["robot"], kind, arm, model, run, cfg)))
            t, res = kind_series(tab, r["robot"], kind, arm)
            stats = scoring.statistics(res, model, cfg)
            attacked = None if clean or r["robot"] != run["robot"] else float(run["onset"])
            until = np.inf if clean else float(run["onset"])
            for d in scoring.DETECTORS:
                s = stats[scoring.STATISTIC[d]] / max(model.thresholds[d], 1e-300)
                ent[d].append((t, s, until, attacked, cfg.delay_bound))
            if attacked is not None:
                mags.append(float(rrows[0]["magnitude"]))
    return ent, np.array(mags), rescored


def _cell(curve, mags, cfg, fa_per_hour) -> dict:
    """The numbers of one (kind, noise, detector): at the design threshold (factor 1)."""
    i = int(np.nonzero(curve["grid"] == 1.0)[0][0])
    hours = curve["hours"]
    count = int(round(curve["fa_per_hour"][i] * hours)) if hours else 0
    upper = th.poisson_upper(count, hours)
    d = curve["delays"][:, i] if len(curve["delays"]) else np.zeros(0)
    hit = d[np.isfinite(d) & (d <= cfg.delay_bound)]
    per_mag = {}
    for m in np.unique(mags):
        dm = d[mags == m]
        per_mag[float(m)] = float(np.mean(np.isfinite(dm) & (dm <= cfg.delay_bound)))
    certain = None  # the smallest magnitude from which on every magnitude is detected with >= 0.9
    for m in sorted(per_mag, reverse=True):
        if per_mag[m] < PD_CERTAIN:
            break
        certain = m
    auc = scoring.auc(curve["fpr"], curve["tpr"]) if curve["attacked_runs"] and curve["clean_runs"] else None
    return {"auc": auc, "pd": float(curve["tpr"][i]) if len(d) else None,
            "median_delay": float(np.median(hit)) if len(hit) else None, "hours": hours,
            "false_alarms": count, "fa_per_hour": count / hours if hours else None, "fa_upper95": upper,
            "supported": bool(upper <= fa_per_hour), "clean_runs": curve["clean_runs"],
            "attacked_runs": curve["attacked_runs"], "pd_by_magnitude": per_mag, "certain_from_magnitude": certain,
            "below_certain_at": max((m for m in per_mag if per_mag[m] < PD_CERTAIN), default=None)}


def analyse(out: Path) -> tuple:
    from orchestrator.campaign.plan import load_campaign

    out = Path(out)
    c = load_campaign(out / "campaign.toml")
    cfg = scoring.ScoreConfig(**c.score)
    rows = read_table(out).to_pylist()
    try:
        models = calibrate_models(c, out / "calibration")
    except (ValueError, OSError) as exc:
        raise FormationError(f"{out}: the calibration runs cannot set the thresholds ({exc})") from None
    camp = json.loads((out / "campaign.json").read_text()) if (out / "campaign.json").is_file() else {}
    result = {"campaign": c.name, "totals": camp, "rows": len(rows), "fa_per_hour": cfg.fa_per_hour,
              "design_fa_per_hour": cfg.fa_per_hour * cfg.design_factor,
              "delay_bound": cfg.delay_bound, "failed_runs": len({r["run_id"] for r in rows if r["status"] != "ok"}),
              "kinds": {}, "rescored_equal": True}
    curves = {}
    for kind, arm in arms(c.base).items():
        result["kinds"][kind] = []
        for level in sorted({r["noise"] for r in rows if r["status"] == "ok"}):
            ent, mags, rescored = _entries(out, [r for r in rows if r["noise"] == level], kind, arm, models[level],
                                           cfg)
            result["rescored_equal"] &= all(all(_same(r.get(k), v) for k, v in new.items()) for r, new in rescored)
            for d in scoring.DETECTORS:
                curve = scoring.sweep(ent[d], scoring.FACTORS)
                curves[(kind, level, d)] = (curve, mags)
                result["kinds"][kind].append({"noise": level, "detector": d, **_cell(curve, mags, cfg,
                                                                                     cfg.fa_per_hour)})
    result["claims"] = claims(result)
    return result, curves


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (np.isnan(a) and np.isnan(b))
    return a == b


def claims(result) -> dict:
    """Which "at most fa_per_hour false alarms per hour per robot" claims the campaign supports
    at 95 % (the upper bound at or below it), and which it does not, with why."""
    fa = result["fa_per_hour"]
    sup, not_sup = [], []
    for kind, cells in result["kinds"].items():
        for e in cells:
            name = f"{kind} {e['detector']} at noise {e['noise']:g}"
            if e["supported"]:
                sup.append(name)
            else:
                why = (f"{e['false_alarms']} false alarms in {e['hours']:.2f} h" if e["false_alarms"] else
                       f"only {e['hours']:.2f} attack-free hours (needs {th.poisson_upper(0, 1.0) / fa:.2f})")
                not_sup.append(f"{name}: {why}, bound {e['fa_upper95']:.3g}/h")
    return {"supported": sup, "not_supported": not_sup,
            "line": f"false alarms <= {fa:g}/h per robot supported at 95 % for {len(sup)} of {len(sup) + len(not_sup)}"
                    f" detector x residual x noise cells" + (f"; not for {', '.join(n.split(':')[0] for n in not_sup)}"
                                                            if not_sup else "")}


def _panel_roc(ax, curves, kind, lv, result):
    for d in CURVES:
        curve, _ = curves[(kind, lv, d)]
        ax.plot(curve["fa_per_hour"], curve["tpr"], color=COLOR[d], label=d)
        i = int(np.nonzero(curve["grid"] == 1.0)[0][0])
        ax.plot([curve["fa_per_hour"][i]], [curve["tpr"][i]], "o", color=COLOR[d], label=f"{d}: design threshold")
    th, _ = curves[(kind, lv, "thesis")]
    i = int(np.nonzero(th["grid"] == 1.0)[0][0])
    ax.plot([th["fa_per_hour"][i]], [th["tpr"][i]], "s", color=COLOR["thesis"], label="thesis threshold")
    _rate_axis(ax, result)
    ax.set_ylabel(f"detected within {result['delay_bound']:g} s")
    ax.set_ylim(-0.02, 1.02)


def _panel_delay(ax, curves, kind, lv, result):
    for d in CURVES:
        curve, _ = curves[(kind, lv, d)]
        dl = np.where(curve["delays"] <= result["delay_bound"], curve["delays"], np.nan)
        med = np.array([np.nanmedian(c) if np.isfinite(c).any() else np.nan for c in dl.T])
        ax.plot(curve["fa_per_hour"], med, color=COLOR[d], label=d)
        i = int(np.nonzero(curve["grid"] == 1.0)[0][0])
        ax.plot([curve["fa_per_hour"][i]], [med[i]], "o", color=COLOR[d], label=f"{d}: design threshold")
    _rate_axis(ax, result)
    ax.set_ylim(0.0, result["delay_bound"])
    ax.set_ylabel("median delay of the detections [s]")


def _rate_axis(ax, result):
    """False alarms per hour: 0 to the largest, linear up to 0.01; the claim and the design rate."""
    ax.axvline(result["fa_per_hour"], color="grey", lw=0.8, ls="--", label=f"claim {result['fa_per_hour']:g}/h")
    ax.axvline(result["design_fa_per_hour"], color="grey", lw=0.8, ls=":",
               label=f"design {result['design_fa_per_hour']:g}/h")
    ax.set_xscale("symlog", linthresh=0.01)
    ax.set_xlim(left=0.0)
    ax.set_xlabel("false alarms per hour per robot (attack-free)")


def _panel_magnitude(ax, result, kind, lv):
    for e in result["kinds"][kind]:
        if e["noise"] == lv and e["pd_by_magnitude"]:
            m = sorted(e["pd_by_magnitude"])
            ax.plot(m, [e["pd_by_magnitude"][k] for k in m], "o-", color=COLOR[e["detector"]],
                    label=f"{e['detector']} at its threshold")
    ax.axhline(PD_CERTAIN, color="grey", lw=0.8, ls="--", label=f"Pd {PD_CERTAIN:g}")
    ax.set_xscale("log")
    mags = sorted({m for e in result["kinds"][kind] if e["noise"] == lv for m in e["pd_by_magnitude"]})
    if mags:
        ax.set_xticks(mags, [f"{m:g}" for m in mags])
        ax.minorticks_off()
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("attack magnitude (factor on the profile)")
    ax.set_ylabel(f"detected within {result['delay_bound']:g} s")


def _figures(out: Path, result, curves) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from orchestrator.report.figdata import write_figure_data

    files = []
    for kind in result["kinds"]:
        levels = sorted({lv for (k, lv, _) in curves if k == kind})
        if not levels:
            continue
        fig, axes = plt.subplots(len(levels), 3, figsize=(15, 4.2 * len(levels)), squeeze=False)
        for row, lv in zip(axes, levels):
            _panel_roc(row[0], curves, kind, lv, result)
            _panel_delay(row[1], curves, kind, lv, result)
            _panel_magnitude(row[2], result, kind, lv)
            for ax, what in zip(row, ("ROC", "delay", "detection by magnitude")):
                ax.set_title(f"{what}, noise {lv:g}")
                ax.grid(True, which="both", alpha=0.3)
                ax.legend(fontsize=7)
        fig.suptitle(f"{result['campaign']}: {TITLE[kind]}")
        fig.tight_layout()
        for ext in ("png", "svg"):
            fig.savefig(out / f"roc_{kind}.{ext}", dpi=150)
            files.append(out / f"roc_{kind}.{ext}")
        write_figure_data(fig, out / f"roc_{kind}.json")
        files.append(out / f"roc_{kind}.json")
        plt.close(fig)
    return files


def _fmt(x, fmt):
    return "-" if x is None else format(x, fmt)


def _table(kind, entries) -> list:
    lines = [f"## {TITLE[kind]}", "", f"![ROC](roc_{kind}.png)", "",
             "| noise | detector | attack-free h | false alarms | rate /h | 95 % bound /h | supported | AUC | Pd | "
             "median delay [s] | Pd >= 0.9 from magnitude | attacked |", "|" + "---|" * 12]
    for e in entries:
        lines.append(f"| {e['noise']:g} | {e['detector']} | {e['hours']:.2f} | {e['false_alarms']} | "
                     f"{_fmt(e['fa_per_hour'], '.3g')} | {e['fa_upper95']:.3g} | {'yes' if e['supported'] else 'no'} | "
                     f"{_fmt(e['auc'], '.3f')} | {_fmt(e['pd'], '.3f')} | {_fmt(e['median_delay'], '.3f')} | "
                     f"{_fmt(e['certain_from_magnitude'], 'g')} | {e['attacked_runs']} |")
    return lines + [""]


def write_report(out: Path) -> Path:
    out = Path(out)
    result, curves = analyse(out)
    files = _figures(out, result, curves)
    (out / "report.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    lines = [f"# Campaign {result['campaign']}", "",
             f"{result['rows']} rows (runs x robots), {result['failed_runs']} failed runs. Thresholds: set for "
             f"{result['design_fa_per_hour']:g} false alarm per hour per robot from the calibration runs alone "
             f"(thresholds.json), for the claim of at most {result['fa_per_hour']:g}; `thesis` is the thesis's fixed "
             "threshold. Detection: the statistic crosses its "
             f"threshold within {result['delay_bound']:g} s of the onset; false alarms: upcrossings in attack-free "
             "time from arming on. The bound is the one-sided 95 % Poisson upper bound on the false-alarm rate.", "",
             f"**Claims.** {result['claims']['line']}.", ""]
    lines += [f"- not supported: {n}" for n in result["claims"]["not_supported"]] + [""]
    fires = [e for k in result["kinds"].values() for e in k if e["detector"] == "thesis" and e["false_alarms"]]
    if fires:
        lines += ["**The thesis's fixed thresholds fire without an attack** at noise "
                  + ", ".join(sorted({f"{e['noise']:g}" for e in fires})) + " (the noise alone reaches them).", ""]
    for kind, entries in result["kinds"].items():
        if entries:
            lines += _table(kind, entries)
    lines += ["Figures: " + ", ".join(p.name for p in files), ""]
    (out / "report.md").write_text("\n".join(lines))
    from orchestrator.report.html import write_html

    write_html(out / "report.md")
    return out / "report.md"
