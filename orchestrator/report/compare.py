"""The mitigation comparison of the report: each robot's TRUE tracking-error norm (the one the
table's "mean norm(e) last 20 s" averages), mitigated against unmitigated, on a log axis over
the run, with a linear inset of the last 20 s where the table's numbers come from."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from orchestrator.report import style
from orchestrator.report.analysis import series_of
from orchestrator.report.figdata import write_figure_data

LAST = 20.0  # [s] the window of the table's mean, shown linear in the inset


def load_results(folder: Path):
    """A scenario folder's results (CSV, Parquet or MCAP) as an object with ``time`` and
    ``column(name)``, or None."""
    try:
        if (folder / "results.mcap").is_file():
            cols = _mcap_columns(folder / "results.mcap")
        elif (folder / "results.parquet").is_file():
            import pyarrow.parquet as pq

            table = pq.read_table(folder / "results.parquet")
            cols = {n: table.column(n).to_numpy() for n in table.column_names}
        else:
            header = (folder / "results.csv").open().readline().strip().split(",")
            data = np.loadtxt(folder / "results.csv", delimiter=",", skiprows=1, ndmin=2)
            cols = {n: data[:, k] for k, n in enumerate(header)}
    except (OSError, ValueError, KeyError, ImportError, TypeError):
        return None
    return SimpleNamespace(time=cols["time"], column=cols.__getitem__)


def _mcap_columns(path: Path) -> dict:
    """The recorded columns of a ``results.mcap`` (:mod:`orchestrator.run.topics`: the column
    of each field is in its schema's description)."""
    import json

    from mcap.reader import make_reader

    cols: dict = {"time": []}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        names = {}
        for ch in summary.channels.values():
            props = json.loads(summary.schemas[ch.schema_id].data).get("properties", {})
            if ch.topic.startswith("/") and all("description" in p for p in props.values()):
                names[ch.topic] = {k: p["description"].split(" [")[0] for k, p in props.items()}
        first = min(names)  # one component's channel gives the recording instants
        for _, ch, m in reader.iter_messages(topics=list(names)):
            msg = json.loads(m.data)
            if ch.topic == first:
                cols["time"].append(m.log_time / 1e9)
            for k, col in names[ch.topic].items():
                cols.setdefault(col, []).append(np.nan if msg.get(k) is None else msg[k])
    return {k: np.asarray(v, dtype=float) for k, v in cols.items()}


def true_errors(res, summary) -> dict:
    """robot -> its true tracking-error norm over ``res.time``."""
    return {r: series_of(res, r, info.get("leader"))["true_tracking_error"] for r, info in summary["robots"].items()}


def mitigation_figure(out_dir: Path, a: dict, b: dict):
    """Mitigated (summary ``a``) against unmitigated (``b``), from the two scenario folders'
    results; None when either is missing."""
    ra, rb = load_results(out_dir / a["scenario"]), load_results(out_dir / b["scenario"])
    if ra is None or rb is None:
        return None
    try:
        ea, eb = true_errors(ra, a), true_errors(rb, b)
    except KeyError:  # results without the columns the true error needs
        return None
    from orchestrator.report.figures import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=style.size(7, 4.2))
    inset = ax.inset_axes([0.1, 0.06, 0.86, 0.34])  # in the band below the data (ylim below)
    inset.set_zorder(5)  # over the mitigation lines
    t_end = float(ra.time[-1])
    for i, r in enumerate(ea):
        for res, err, ls, what in ((ra, ea[r], "-", "mitigated"), (rb, eb.get(r), "--", "unmitigated")):
            if err is None:
                continue
            ax.plot(res.time, np.where(err > 0, err, np.nan), ls, color=f"C{i % 10}", lw=1, label=f"{r}, {what}")
            last = res.time >= res.time[-1] - LAST
            inset.plot(res.time[last], err[last], ls, color=f"C{i % 10}", lw=0.9, label=f"_{r}, {what}")
        on = a["robots"][r].get("alarm_time")
        if on is not None and a.get("mitigation_delay") is not None:
            ax.axvline(on + a["mitigation_delay"], color=f"C{i % 10}", lw=0.7, ls=":",
                       label=f"{r} mitigation on {on + a['mitigation_delay']:.2f} s")
    ax.set_yscale("log")
    pos = np.concatenate([e[np.isfinite(e) & (e > 0)] for e in (*ea.values(), *eb.values())])
    if len(pos) and pos.min() < pos.max():  # the lowest 40 % of the axis left free for the inset
        lo, hi = np.log10(pos.min()), np.log10(pos.max())
        ax.set_ylim(10 ** (lo - 0.8 * (hi - lo + 1)), 10 ** (hi + 0.3))
        decades = range(int(np.ceil(lo)), int(np.floor(hi)) + 1)
        if len(decades) >= 2:  # ticks on the data's decades only: none in the inset's band
            ax.set_yticks([10.0 ** k for k in decades[:: max(1, len(decades) // 4)]])
            ax.minorticks_off()
    ax.set_xlabel("t [s]")
    ax.set_ylabel("||e|| true tracking error")
    inset.set_xlim(t_end - LAST, t_end)
    inset.set_title(f"last {LAST:g} s (linear)", fontsize=6)
    inset.tick_params(labelsize=6)
    inset.set_xticks(np.linspace(t_end - LAST, t_end, 3))
    style.title(ax, f"true tracking error: {a['scenario']} (FLNN mitigation) vs {b['scenario']}")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.24 if style.paper() else -0.12), ncol=2 if style.paper()
              else 3, fontsize=6 if style.paper() else 7, frameon=False)  # below the axes, off the data
    path = out_dir / f"{a['scenario']}_vs_{b['scenario']}.png"
    fig.tight_layout()
    for ext in style.extensions():
        fig.savefig(path.with_suffix(f".{ext}"), dpi=150)
    write_figure_data(fig, path.with_suffix(".json"))
    plt.close(fig)
    return path
