"""The figures' two styles: ``screen`` (the report: 7 in wide, a title naming the scenario) and
``paper`` (a journal column: 3.5 in wide, 8 pt text, no title, the caption says what it is;
PDF beside PNG and SVG). ``with use("paper"):`` draws every figure of the block in it."""

from __future__ import annotations

import contextlib

STYLES = ("screen", "paper")
COLUMN_WIDTH = 3.5  # [in] one column of a two-column journal (IEEE: 3.5 in)
_PAPER_RC = {"font.size": 8, "axes.labelsize": 8, "axes.titlesize": 8, "xtick.labelsize": 7, "ytick.labelsize": 7,
             "legend.fontsize": 6, "lines.linewidth": 0.9, "axes.linewidth": 0.6, "legend.frameon": False,
             "savefig.bbox": "tight", "savefig.pad_inches": 0.02, "font.family": "serif", "pdf.fonttype": 42,
             "svg.fonttype": "none"}
_current = ["screen"]


def check(name: str | None) -> None:
    """A style name, checked before anything runs (one line naming it)."""
    if name is not None and name not in STYLES:
        from cosim_core.errors import ScenarioError

        raise ScenarioError(f"figure style {name!r}: expected one of {', '.join(STYLES)}")


@contextlib.contextmanager
def use(name: str | None):
    """Draw in style ``name`` (None: screen) inside the block."""
    import matplotlib

    check(name)
    name = name or "screen"
    _current.append(name)
    try:
        with matplotlib.rc_context(_PAPER_RC if name == "paper" else {}):
            yield
    finally:
        _current.pop()


def paper() -> bool:
    return _current[-1] == "paper"


def size(width: float, height: float) -> tuple[float, float]:
    """A figure's size in inches: as given on screen, scaled to the column width on paper."""
    if not paper():
        return width, height
    return COLUMN_WIDTH, round(height * COLUMN_WIDTH / width * 1.15, 2)


def title(ax, text: str) -> None:
    """The title on screen; none on paper (the caption carries it)."""
    if not paper():
        ax.set_title(text, fontsize=8)


def legend(ax, **kw):
    """The legend, out of the data's way: on screen to the right of the axes, one column; on
    paper below them (the figure grows to hold it: savefig with a tight box)."""
    kw.pop("loc", None)
    if paper():
        kw.pop("fontsize", None)
        return ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=kw.pop("ncol", 2), **kw)
    kw.pop("ncol", None)
    return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kw)


def extensions() -> tuple[str, ...]:
    return ("png", "svg", "pdf") if paper() else ("png", "svg")
