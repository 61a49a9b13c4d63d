"""One panel per channel where a norm mixes units: each robot's true estimation error x_hat - x
(the observer against the plant's true state) per state channel, each panel in its physical
unit. The leader's state is (x, y, theta, v, w), a follower's (L, psi, theta, v, w): the panels
are the channels that share a unit and a meaning."""

from __future__ import annotations

from formation_law.control import FOLLOWER, LEADER
from orchestrator.report import style

# (panel label, unit, {role: index into the state of analysis.series_of})
PANELS = (("x (leader), L (followers)", "m", {LEADER: 0, FOLLOWER: 0}), ("y", "m", {LEADER: 1}),
          ("psi", "rad", {FOLLOWER: 1}), ("theta", "rad", {LEADER: 2, FOLLOWER: 2}),
          ("v", "m/s", {LEADER: 3, FOLLOWER: 3}), ("w", "rad/s", {LEADER: 4, FOLLOWER: 4}))
LINEAR_BELOW = 1e-6  # symlog: linear within +-1e-6, so an exact zero is drawn at 0


def estimation_channels(plt, t, series, styles, scenario, mark, save):
    """The figure ``estimation_error_channels`` of a formation run."""
    from matplotlib.ticker import SymmetricalLogLocator

    panels = [p for p in PANELS if any(s["role"] in p[2] for s in series.values())]
    fig, axes = plt.subplots(len(panels), 1, figsize=style.size(7, 1.0 + 1.25 * len(panels)), sharex=True,
                             squeeze=False)
    for ax, (name, unit, index) in zip(axes[:, 0], panels):
        for r, s in series.items():
            j = index.get(s["role"])
            if j is not None:
                color, ls = styles[r]
                ax.plot(t, s["estimation_error_channels"][:, j], color=color, ls=ls, lw=0.9, label=r)
        ax.set_yscale("symlog", linthresh=LINEAR_BELOW)
        ax.yaxis.set_major_locator(SymmetricalLogLocator(linthresh=LINEAR_BELOW, base=1000))  # every 3rd decade
        ax.axhline(0.0, color="0.55", lw=0.6, ls=(0, (1, 2)))
        ax.set_ylabel(f"{name} [{unit}]", fontsize=7)
        ax.tick_params(labelsize=6)
        mark(ax)
    axes[-1, 0].set_xlabel("t [s]")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    keep = {lab: h for h, lab in zip(handles, labels)}  # robots and marks once
    axes[0, 0].legend(keep.values(), keep.keys(), fontsize=6, ncol=3, loc="upper left")
    style.title(axes[0, 0], scenario_title(scenario))
    save(fig, "estimation_error_channels")


def scenario_title(scenario) -> str:
    return f"true estimation error x_hat - x per channel (symlog: linear within +-{LINEAR_BELOW:g})\n" \
           f"{scenario.title or scenario.name}"
