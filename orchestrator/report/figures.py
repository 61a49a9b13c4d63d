"""Figures like the thesis's (150 dpi PNG and SVG: thresholds, arming, alarms, attack windows,
mitigation start, log scales without clamping) and a Markdown report over all scenarios."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from cosim_core.results import write_text
from fmus.names import ALARM_TIME, AUX, CTRL, MITIGATION, NN_NORM, PLANT, RESIDUAL_NORM, component
from orchestrator.report import style
from orchestrator.report.analysis import robot_series, robots_of
from orchestrator.report.channels import estimation_channels
from orchestrator.report.compare import mitigation_figure
from orchestrator.report.figdata import write_figure_data

logger = logging.getLogger(__name__)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _of(res, role: str, var: str):
    """A robot's recorded ``var`` of its component ``role``, as a function of the robot."""
    return lambda r: res.column(f"{component(r, role)}.{var}")


# the order a reader takes them in: where the robots went, how well they tracked, what the
# detectors saw, what the auxiliary system saw, what the FLNN learnt, then the covert attack's
FIGURE_ORDER = ("trajectories", "tracking_error_norms", "residual_norms", "estimation_error_channels",
                "aux_residual_norms", "nn_weight_norms", "covert_estimation_error", "covert_trajectory")


def in_order(paths) -> list:
    """Figure files in :data:`FIGURE_ORDER` (any other after them, by name)."""
    rank = {n: i for i, n in enumerate(FIGURE_ORDER)}
    return sorted(paths, key=lambda p: (rank.get(Path(p).stem, len(rank)), Path(p).stem))


def figures(res, system, scenario, out_dir) -> list[Path]:
    """Write the scenario's figures; returns their paths."""
    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t = res.time
    robots = robots_of(system)
    series = {r: robot_series(res, system, r) for r in robots}
    paths = []

    def save(fig, name):
        fig.tight_layout()
        for ext in style.extensions():  # 150 dpi PNG for the report, SVG (and PDF on paper) for papers
            fig.savefig(out_dir / f"{name}.{ext}", dpi=300 if style.paper() and ext == "png" else 150,
                        bbox_inches="tight")  # the legend beside or below the axes is in the file
        write_figure_data(fig, out_dir / f"{name}.json")
        plt.close(fig)
        paths.append(out_dir / f"{name}.png")

    def mark(ax):
        _mark_attacks(ax, scenario, float(t[-1]) if len(t) else 0.0)

    _trajectories(plt, res, robots, scenario, save)
    styles = {r: (f"C{i % 10}", ("-", "--", "-.", ":")[i % 4]) for i, r in enumerate(robots)}  # coinciding curves

    mitigation = _mitigation_start(res) if scenario.mitigation.enable else None

    def per_robot(key_fn, name, ylabel, **kw):
        _per_robot(plt, t, robots if kw.get("only") is None else kw.pop("only"), styles, mitigation, mark, save,
                   scenario, key_fn, name, ylabel, **{k: v for k, v in kw.items() if k != "only"})

    per_robot(lambda r: series[r]["true_tracking_error"], "tracking_error_norms",
              "||e|| true (channels in SI units)", log=True)
    per_robot(_of(res, CTRL, RESIDUAL_NORM), "residual_norms",
              "||x_hat - y|| (5 channels, SI units)", log=True,
              threshold=scenario.detector.threshold, alarm=_alarm_of(res, CTRL))
    per_robot(_of(res, AUX, RESIDUAL_NORM), "aux_residual_norms",
              "||Z_hat - Z|| (channels in SI units)", log=True,
              threshold=scenario.aux_detector.threshold, alarm=_alarm_of(res, AUX))
    estimation_channels(plt, t, series, styles, scenario, mark, save)
    learning = [r for r in robots if np.any(res.column(f"{component(r, CTRL)}.nn.w_norm") != 0)]
    per_robot(_of(res, CTRL, NN_NORM), "nn_weight_norms",
              "||W_hat||_F" + ("" if learning else " (no mitigation: all zero)"), only=learning or robots[:1],
              alarm=_mitigation_start(res) if scenario.mitigation.enable else None, what="mitigation on")
    if any(a.type == "covert" for a in scenario.attacks):
        _covert(plt, res, series, scenario, save, mark)
    return paths


def _per_robot(plt, t, shown, styles, mitigation, mark, save, scenario, key_fn, name, ylabel, log=False,
               threshold=None, alarm=None, what="alarm"):
    """One figure of a quantity per robot: alarms, mitigation and "= 0" marked."""
    fig, ax = plt.subplots(figsize=style.size(7, 3.6))
    ys = {r: np.asarray(key_fn(r), dtype=float) for r in shown}
    floor = _log_floor(ys.values(), threshold) if log else None
    for r, y in ys.items():
        color, ls = styles[r]
        # log axes: exact zeros drawn on the "= 0" line below every positive value
        ax.plot(t, np.where(y > 0, y, floor) if log else y, color=color, ls=ls, lw=1, label=r)
        at = alarm(r) if alarm else None
        if at is not None and len(t):  # at the alarm's own time (between recorded samples)
            ya = float(np.interp(at, t, y))
            ax.plot([at], [ya if ya > 0 or not log else floor], "v", color=color, ms=7,
                    label=f"{r} {what} {at:.2f} s")
        on = mitigation(r) if mitigation is not None and what != "mitigation on" else None
        if on is not None:  # where the FLNN's compensation starts acting
            ax.axvline(on, color=color, lw=0.8, ls=":", label=f"{r} mitigation on {on:.2f} s")
    if log:
        ax.set_yscale("log")
        if floor is not None and any(np.any(y <= 0) for y in ys.values()):
            ax.axhline(floor, color="0.55", lw=0.8, ls=(0, (1, 2)), label="= 0 (exact zeros drawn here)")
    if threshold is not None:
        ax.axhline(threshold, color="r", lw=0.9, ls="--", label=f"threshold {threshold:g}")
    mark(ax)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    style.title(ax, _title(scenario, name.replace("_", " ")))
    style.legend(ax, fontsize=7, ncol=2)
    save(fig, name)


def _mark_attacks(ax, scenario, t_end: float):
    """Attack windows shaded (the covert sensor replacement lighter), each robot's with its own
    edge and legend entry (overlapping windows are told apart), the arming time dashed."""
    ax.axvline(scenario.detector.arm_time, color="grey", lw=0.8, ls="--", label="detectors armed")
    for i, a in enumerate(scenario.attacks):  # no hatches over the curves: a light fill, its own edge colour
        end = min(a.onset + a.duration, t_end) if np.isfinite(a.duration) else t_end
        edge = ("darkred", "purple", "saddlebrown", "teal", "olive")[i % 5]
        if a.onset < t_end:
            ax.axvspan(a.onset, max(end, a.onset), facecolor="r", alpha=0.08, edgecolor=edge, lw=1.0,
                       label=f"actuator attack on {a.robot}")
        if a.type == "covert" and a.sensor_onset is not None and a.sensor_onset < t_end:
            s_end = min(a.sensor_onset + a.sensor_duration, t_end) if np.isfinite(a.sensor_duration) else t_end
            ax.axvspan(a.sensor_onset, s_end, facecolor="orange", alpha=0.06, edgecolor=edge, lw=0.6, ls=":",
                       label=f"sensors of {a.robot} replaced")


def _title(scenario, what: str) -> str:
    """What the figure shows, then the scenario it is of (its title, else its name)."""
    return f"{what}\n{scenario.title or scenario.name}"


def _log_floor(series, threshold=None) -> float:
    """Where exact zeros go on a log axis: a decade below the smallest positive value (and the
    threshold), so "= 0" is visible, never mistaken for a small value."""
    pos = [float(np.min(y[y > 0])) for y in series if np.any(y > 0)]
    lo = min(pos + ([threshold] if threshold else []), default=1.0)
    return float(10.0 ** (np.floor(np.log10(lo)) - 1))


def _alarm_of(res, role):
    """When a robot's detector of component ``role`` raised its alarm (None: never)."""
    def at(r):
        a = res.column(f"{component(r, role)}.{ALARM_TIME}")
        return float(a[-1]) if len(a) and a[-1] >= 0 else None
    return at


def _mitigation_start(res):
    def at(r):
        m = res.column(f"{component(r, CTRL)}.{MITIGATION}")
        k = np.nonzero(m > 0.5)[0]
        return float(res.time[k[0]]) if len(k) else None
    return at


MAX_GENERIC_FIGURES = 40  # components drawn for a system that is not a formation


def system_figures(res, system, scenario, out_dir) -> list[Path]:
    """Any system: per component, its recorded numeric outputs over time (Integer and Boolean
    outputs as steps), one axis per unit."""
    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t = res.time.astype(float)
    by_comp = {}
    for j, col in enumerate(res.columns[1:], start=1):
        if res.types and res.types[j] == "String":
            continue
        comp = max((n for n in system.components if col.startswith(n + ".")), key=len, default=col)
        by_comp.setdefault(comp, []).append(j)
    paths = []
    for i, (comp, cols) in enumerate(by_comp.items()):
        if i == MAX_GENERIC_FIGURES:
            logger.warning("%s: figures for the first %d components only (results.csv has all)", scenario.name, i)
            break
        units = list(dict.fromkeys((res.units[j] if res.units else "") for j in cols))
        fig, axes = plt.subplots(len(units), 1, figsize=style.size(7, 1.2 + 2.2 * len(units)), sharex=True,
                                 squeeze=False)
        for ax, unit in zip(axes[:, 0], units):
            for j in cols:
                if (res.units[j] if res.units else "") != unit:
                    continue
                discrete = res.types and res.types[j] in ("Integer", "Boolean", "Enumeration")
                ax.plot(t, res.data[:, j].astype(float), lw=1, drawstyle="steps-post" if discrete else "default",
                        label=res.columns[j][len(comp) + 1:])
            ax.set_ylabel(f"[{unit}]" if unit else "value")
            style.legend(ax, fontsize=8)  # beside the axes, off the data
        axes[-1, 0].set_xlabel("t [s]")
        style.title(axes[0, 0], f"{scenario.name}: {comp}")
        fig.tight_layout()
        p = out_dir / f"{_file_name(comp)}.png"
        for ext in style.extensions():
            fig.savefig(p.with_suffix(f".{ext}"), dpi=300 if style.paper() and ext == "png" else 150,
                        bbox_inches="tight")
        plt.close(fig)
        paths.append(p)
    return paths


def _file_name(name: str) -> str:
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in name) or "component"


def _trajectories(plt, res, robots, scenario, save):
    t = res.time
    onsets = {}
    for a in scenario.attacks:  # each attacked robot's first onset, on that robot only
        onsets[a.robot] = min(onsets.get(a.robot, a.onset), a.onset)
    fig, ax = plt.subplots(figsize=style.size(7, 5))
    ax.plot(res.column("cart.pose.x"), res.column("cart.pose.y"), "k--", lw=1, label="reference cart")
    for r in robots:
        x, y = res.column(f"{component(r, PLANT)}.pose.x"), res.column(f"{component(r, PLANT)}.pose.y")
        ax.plot(x, y, lw=1.2, label=r)
        k = int(np.searchsorted(t, onsets[r])) if r in onsets else len(t)
        if k < len(t):
            ax.plot(x[k], y[k], "kx", ms=8, label=f"{r}: attack onset ({onsets[r]:g} s)")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    style.title(ax, _title(scenario, "trajectories"))
    ax.axis("equal")
    style.legend(ax, fontsize=8)
    save(fig, "trajectories")


def _covert(plt, res, series, scenario, save, mark):
    """For covert attacks: the residual the robot sees against its true estimation error."""
    t = res.time
    fig, ax = plt.subplots(figsize=style.size(7, 3.6))
    for a in scenario.attacks:
        r = a.robot
        seen, true = res.column(f"{component(r, CTRL)}.residual.norm"), series[r]["true_estimation_error"]
        floor = _log_floor([seen, true])
        ax.plot(t, np.where(seen > 0, seen, floor), lw=1, label=f"{r}: residual the robot sees")
        ax.plot(t, np.where(true > 0, true, floor), lw=1, label=f"{r}: true estimation error")
        if (np.any(seen <= 0) or np.any(true <= 0)) and "= 0" not in {ln.get_label()[:3] for ln in ax.get_lines()}:
            ax.axhline(floor, color="0.55", lw=0.8, ls=(0, (1, 2)), label="= 0 (exact zeros drawn here)")
    ax.set_yscale("log")
    mark(ax)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("norm (channels in SI units)")
    style.title(ax, _title(scenario, "falsified vs true estimation error"))
    style.legend(ax, fontsize=8)
    save(fig, "covert_estimation_error")
    _believed(plt, res, scenario, save)


def _believed(plt, res, scenario, save):
    """Under a covert attack: where the robot is against where its sensors say it is (which, for
    a leader, is the reference cart's line: drawn over it), and below, how far apart the two are."""
    fig, (ax, gap) = plt.subplots(2, 1, figsize=style.size(7, 6.5), gridspec_kw={"height_ratios": [3, 1.2]})
    t = res.time
    ax.plot(res.column("cart.pose.x"), res.column("cart.pose.y"), color="0.6", lw=2.5, label="reference cart",
            zorder=1)
    for i, a in enumerate(x for x in scenario.attacks if x.type == "covert"):
        try:
            bx, by = res.column(f"{a.robot}.attacker.sensor_out.x"), res.column(f"{a.robot}.attacker.sensor_out.y")
        except KeyError:
            continue
        x, y = res.column(f"{a.robot}.plant.pose.x"), res.column(f"{a.robot}.plant.pose.y")
        on = t >= (a.sensor_onset if a.sensor_onset is not None else a.onset)
        ax.plot(x, y, "-", color=f"C{i}", lw=1.2, label=f"{a.robot}: true", zorder=2)
        ax.plot(bx[on], by[on], "--", color="k", lw=1.2, dashes=(4, 3), zorder=3,
                label=f"{a.robot}: what its sensors report")
        if on.any():
            k = int(np.argmax(on))
            ax.plot([x[k]], [y[k]], "o", color=f"C{i}", zorder=4, label=f"{a.robot}: sensors replaced ({t[k]:.2f} s)")
            gap.plot(t[on], np.hypot(x[on] - bx[on], y[on] - by[on]), color=f"C{i}", lw=1.2,
                     label=f"{a.robot}: true - reported position")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.axis("equal")
    style.title(ax, _title(scenario, "true vs believed trajectory"))
    style.legend(ax, fontsize=8)
    gap.set_xlabel("t [s]")
    gap.set_ylabel("distance [m]")
    style.legend(gap, fontsize=8)
    save(fig, "covert_trajectory")


def _fmt(v, digits=3):
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def write_report(summaries: list, out_dir, figure_dirs: dict) -> Path:
    """report.md: detection table, mitigation comparison and every scenario's figures."""
    out_dir = Path(out_dir)
    formations = [s for s in summaries if "robots" in s]
    title = "Attack detection and mitigation in mobile robot formations: co-simulation report" if formations \
        else "Co-simulation report"
    lines = [f"# {title}", ""]
    if formations:
        lines += ["## Detection", "",
                  "| scenario | robot | attacked | onset [s] | alarm [s] | aux alarm [s] | residual peak before / "
                  "after onset | aux residual peak | mean norm(e) last 20 s |",
                  "|---|---|---|---|---|---|---|---|---|"]
    for s in formations:
        for r, i in s["robots"].items():
            lines.append(f"| {s['scenario']} | {r} | {i['attack_type'] or 'no'} | {_fmt(i['attack_onset'])} | "
                         f"{_fmt(i['alarm_time'], 5)} | {_fmt(i['aux_alarm_time'], 5)} | "
                         f"{_fmt(i['residual_peak_before_onset'])} / {_fmt(i['residual_peak_after_onset'])} | "
                         f"{_fmt(i['aux_residual_peak'])} | {_fmt(i['mean_tracking_error_last_20s'])} |")
    by_name = {s["scenario"]: s for s in summaries}
    comps = [(s, by_name.get(s.get("compare", {}).get("baseline"))) for s in summaries if s.get("compare")]
    comps = [(a, b) for a, b in comps if b is not None and "robots" in a and "robots" in b]
    if comps:
        lines += ["", "## Mitigation", "",
                  "| scenario | baseline | robot | mean norm(e) last 20 s | baseline | reduction |",
                  "|---|---|---|---|---|---|"]
        for a, b in comps:
            for r, i in a["robots"].items():
                x, y = i["mean_tracking_error_last_20s"], b["robots"][r]["mean_tracking_error_last_20s"]
                lines.append(f"| {a['scenario']} | {b['scenario']} | {r} | {x:.4g} | {y:.4g} | "
                             f"{100 * (1 - x / y):.1f} % |")
            fig = mitigation_figure(out_dir, a, b)
            if fig is not None:
                lines += ["", f"![{fig.stem}]({fig.name})", ""]
    for s in summaries:
        lines += ["", f"## {s['scenario']}: {s.get('title', '')}", "",
                  f"status: {s['status']}" + (f" ({s['error']})" if s["error"] else ""), ""]
        if s.get("ended_by"):
            e = s["ended_by"]
            lines += [f"ended at t = {e['time']:.6g} s at the request of component '{e['component']}'", ""]
        if "outputs" in s:
            lines += ["| output | unit | final | min | max |", "|---|---|---|---|---|"]
            listed = list(s["outputs"].items())
            if len(listed) > 200:
                lines.insert(-2, f"(the first 200 of {len(listed)} outputs; summary.json has all)\n")
            for name, o in listed[:200]:
                lines.append(f"| {name} | {o.get('unit') or ''} | {_fmt(o.get('final'), 6)} | "
                             f"{_fmt(o.get('min'), 6)} | {_fmt(o.get('max'), 6)} |")
            lines.append("")
        for p in figure_dirs.get(s["scenario"], []):
            lines.append(f"![{p.stem}]({p.relative_to(out_dir).as_posix()})")
    path = out_dir / "report.md"
    write_text(path, "\n".join(lines) + "\n")
    from orchestrator.report.html import write_html

    write_html(path)  # report.html: the same, self-contained
    return path
