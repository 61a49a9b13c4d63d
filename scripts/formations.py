"""Generated formations on the thesis's trajectory: a star, a chain and a tree of 5, 10 and 30
robots (and what is refused, with the reason), through the co-simulation of the FMUs. Prints a
Markdown table with the closest approach of two robots over each run and exits 1 if a formation
that was admitted came closer than its ``min_spacing`` or did not run to its end.

    python scripts/formations.py [--stop 150] [--sizes 5,10,30] [--fmus DIR]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import formation_cosim as fc  # noqa: E402
from cosim_core.errors import ScenarioError  # noqa: E402
from formation_law import layout  # noqa: E402
from orchestrator.model.formation import tree_parents  # noqa: E402
from orchestrator.model.formation_config import FormationConfig  # noqa: E402


def row(topology: str, n: int, stop: float, fmus, beyond: bool = False) -> tuple[str, bool]:
    """A table row and whether it keeps the rule; ``beyond``: with the amplification check off
    (what the check refuses, run anyway)."""
    table = {"robots": n, "topology": topology, **({"max_amplification": 1e300} if beyond else {})}
    cfg = FormationConfig(robots=n, topology=topology)
    parents = tree_parents(n, topology, cfg.branching)
    depth = max(layout.depth_of(parents))
    try:
        sc = fc.load("attack_free", stop=stop).replace(name=f"{topology}{n}", formation=table)
        geoms = sc.formation.geometries("formations")
    except ScenarioError as exc:
        reason = str(exc).split("[formation]: ", 1)[-1]
        return f"| {topology} | {n} | {depth} | refused | | | {reason[:160]} |", True
    amp = max(layout.amplification(parents, geoms))
    places = layout.places(parents, geoms, 0.4)
    t0 = time.perf_counter()
    r = fc.run(sc, fmus=fmus, figures=False)
    wall = time.perf_counter() - t0
    ca = r.summary.get("closest_approach") or {}
    ok = beyond or (r.ok and ca.get("distance", 0.0) >= sc.formation.min_spacing)
    where = f"{' and '.join(ca.get('robots', []))} at t = {ca.get('t', float('nan')):.1f} s"
    return (f"| {topology} | {n} | {depth} | {amp:.3g} | {layout.closest_pair(places)[0]:.2f} | "
            f"{ca.get('distance', float('nan')):.3f} ({where}) | {'ok' if r.ok else r.summary.get('error')} "
            f"({wall:.0f} s) |"), ok


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--stop", type=float, default=150.0)
    ap.add_argument("--sizes", default="5,10,30")
    ap.add_argument("--fmus")
    ap.add_argument("--beyond", default="chain:6,tree:15,tree:20,chain:10,tree:30",
                    help="formations to run with the amplification check off, to show what it keeps out")
    a = ap.parse_args(argv)
    print(f"formations on the thesis's trajectory (attack_free), {a.stop:g} s; bound: min_spacing "
          f"{layout.MIN_SPACING:g} m, max_amplification {layout.MAX_AMPLIFICATION:g}")
    print("| topology | robots | depth | amplification | closest places [m] | closest approach [m] | run |")
    print("|---|---|---|---|---|---|---|")
    bad = 0
    for topology in ("star", "chain", "tree"):
        for n in (int(s) for s in a.sizes.split(",") if s):
            text, ok = row(topology, n, a.stop, a.fmus)
            print(text, flush=True)
            bad += not ok
    for item in (x for x in a.beyond.split(",") if x):
        topology, n = item.split(":")
        print(row(topology, int(n), a.stop, a.fmus, beyond=True)[0].replace(f"| {topology} |", f"| {topology} "
                                                                              "(check off) |", 1), flush=True)
    print(f"{bad} admitted formation(s) closer than min_spacing or not run to the end")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
