"""What a figure shows, as data next to it (``<figure>.json``): the figure's size, per axes
(insets too) its title, labels, scales, limits, legend entries and whether the legend lies over
the plotting area, every line (label, extent,
mean; short lines, i.e. thresholds, arming lines and alarm markers, in full) and the shaded
spans, read from the drawn artists themselves, so a test or a reader checks the threshold's y
or an alarm's x without reading pixels."""

from __future__ import annotations

import json
import math

import numpy as np


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


def figure_data(fig) -> dict:
    axes = []
    for ax in [a for top in fig.axes for a in (top, *getattr(top, "child_axes", ()))]:  # insets after their axes
        lines = []
        for ln in ax.get_lines():
            x, y = np.asarray(ln.get_xdata(), dtype=float), np.asarray(ln.get_ydata(), dtype=float)
            item = {"label": ln.get_label(), "points": int(len(x)), "linestyle": ln.get_linestyle(),
                    "marker": str(ln.get_marker())}
            if len(x) <= 2:
                item["x"], item["y"] = [_num(v) for v in x], [_num(v) for v in y]
            elif len(x):
                fy = y[np.isfinite(y)]
                item.update({"x_range": [_num(np.nanmin(x)), _num(np.nanmax(x))],
                             "y_range": [_num(fy.min()), _num(fy.max())] if len(fy) else None,
                             "y_mean": _num(fy.mean()) if len(fy) else None})
            lines.append(item)
        spans = []
        for p in ax.patches:  # axvspan: a Rectangle (x, width) or a Polygon, by matplotlib version
            if hasattr(p, "get_width"):
                x0, w = float(p.get_x()), float(p.get_width())
                xs = [x0, x0 + w]
            else:
                xs = list(np.asarray(p.get_xy(), dtype=float)[:, 0])
            spans.append({"label": p.get_label(), "x": [_num(min(xs)), _num(max(xs))], "hatch": p.get_hatch()})
        leg = ax.get_legend()
        axes.append({"title": ax.get_title(), "xlabel": ax.get_xlabel(), "ylabel": ax.get_ylabel(),
                     "xscale": ax.get_xscale(), "yscale": ax.get_yscale(), "xlim": [_num(v) for v in ax.get_xlim()],
                     "inset": ax not in fig.axes, "lines": lines, "spans": spans,
                     "legend": [x.get_text() for x in leg.get_texts()] if leg is not None else [],
                     "legend_over_data": _over(fig, ax, leg)})
    w, h = fig.get_size_inches()
    return {"size_in": [round(float(w), 3), round(float(h), 3)], "axes": axes}


def _over(fig, ax, leg) -> bool | None:
    """Whether the legend's box overlaps the axes' plotting area (None: no legend)."""
    if leg is None:
        return None
    renderer = fig.canvas.get_renderer()
    return bool(leg.get_window_extent(renderer).overlaps(ax.get_window_extent(renderer)))


def write_figure_data(fig, path) -> None:
    with open(path, "w") as f:
        json.dump(figure_data(fig), f, indent=1)
