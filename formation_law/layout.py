"""Where each robot of a formation belongs, and whether a formation can be held.

A follower is placed by its separation L_d and bearing psi_d to its leader (eq. 3, Figure 2:
from the leader's axle centre to the follower's controlled point, the bearing in the leader's
frame). With every heading equal (a formation that holds), the controlled points form a rigid
shape in the root's frame: x ahead, y to the left, the root's controlled point at the origin.
This module computes that shape from the geometries, and geometries from a shape, so that
every topology gives every follower a place of its own:

- ``right-wing`` and ``chain``: each follower at the thesis's geometry (2 m, -120 deg) from
  the previous one, a line behind and to the right (the thesis's formation is the 3-robot
  right wing);
- ``star``: the followers of the one leader in rows behind it, row r with r + 1 places
  (a filled wedge): the first follower has the thesis's place, the second its mirror image;
- ``tree``: a layered tidy drawing: depth d in row d, the leaves side by side in depth-first
  order, each other robot centred over its followers.

Rows are as far apart as the thesis's follower is behind its leader (1.4 m), places in a row
twice as far apart as it is to the side (2 x 1.73 m).

**String stability.** Leader-follower control by separation and bearing reacts to the
leader's accelerations with a lever arm: a follower L to the side of a turning leader must
accelerate more than the leader (Paper I's law feeds the leader's acceleration forward), and
down a path of followers this compounds. :func:`amplification` estimates it for each robot as
the product of (1 + L_i / 2 m) over the leaders on its path (2 m: the thesis's separation). On
the thesis's trajectory with its gains and initial errors (``scripts/formations.py``): a chain of
5 (16) and a tree of 15 (25.2) hold; a chain of 6 (32) closes two robots to 0.31 m, a tree of 20
(101) to 0.05 m; a chain of 10 (512) diverges at t = 0.12 s, a binary tree of 30 (198) at 0.24
s. A generated formation above :data:`MAX_AMPLIFICATION` is refused unless told otherwise.
"""

from __future__ import annotations

import math

from .params import FormationGeometry

MAX_AMPLIFICATION = 28.0  # of the leader's accelerations along a path (string stability, above)
LEVER = 2.0  # [m] the separation that doubles it (the thesis's L_d)
MIN_SPACING = 1.0  # [m] the least distance between two robots' places in a formation that is held


def _offset(g: FormationGeometry, d: float) -> tuple[float, float]:
    """A follower's controlled point from its leader's controlled point, in the leader's frame."""
    return (-d + g.L_d * math.cos(g.psi_d), g.L_d * math.sin(g.psi_d))


def _geometry(dx: float, dy: float, d: float) -> FormationGeometry:
    """The geometry that puts a follower at (dx, dy) from its leader's controlled point."""
    return FormationGeometry(L_d=math.hypot(dx + d, dy), psi_d=math.atan2(dy, dx + d))


def places(parents, geometries, d: float) -> list[tuple[float, float]]:
    """Every robot's controlled point in the root's frame, from each follower's geometry
    (``geometries[i]``; the root's entry is ignored)."""
    from .direct import topological_order

    pts: list = [None] * len(parents)
    for i in topological_order(parents):
        if parents[i] < 0:
            pts[i] = (0.0, 0.0)
        else:
            ox, oy = _offset(geometries[i], d)
            px, py = pts[parents[i]]
            pts[i] = (px + ox, py + oy)
    return pts


def closest_pair(points) -> tuple[float, int, int]:
    """(distance, i, j) of the two closest points (inf, -1, -1 for fewer than two)."""
    best = (math.inf, -1, -1)
    for i in range(len(points)):
        for j in range(i + 1, len(points)):
            dist = math.dist(points[i], points[j])
            if dist < best[0]:
                best = (dist, i, j)
    return best


def amplification(parents, geometries) -> list[float]:
    """Per robot, prod(1 + L_i / LEVER) over the followers on the path from the root to it
    (1 for the root): how much the root's accelerations are amplified on the way (module doc)."""
    from .direct import topological_order

    out = [1.0] * len(parents)
    for i in topological_order(parents):
        if parents[i] >= 0:
            out[i] = out[parents[i]] * (1.0 + geometries[i].L_d / LEVER)
    return out


def depth_of(parents) -> list[int]:
    from .direct import topological_order

    depth = [0] * len(parents)
    for i in topological_order(parents):
        depth[i] = 0 if parents[i] < 0 else depth[parents[i]] + 1
    return depth


def topology_geometries(parents, topology: str, base: FormationGeometry, d: float) -> list:
    """Each follower's geometry for ``topology`` (None for the root), the thesis's ``base``
    where the thesis has one (module doc)."""
    if topology in ("right-wing", "chain"):
        return [None if p < 0 else base for p in parents]
    bx, by = _offset(base, d)  # (-1.4, -1.73) with the thesis's values: behind, to the right
    if topology == "star":
        pts = [(0.0, 0.0)] + _wedge(len(parents) - 1, bx, by)
    elif topology == "tree":
        pts = _tidy(parents, bx, 2 * abs(by))
    else:
        raise ValueError(f"unknown topology {topology!r}")
    return [None if p < 0 else _geometry(pts[i][0] - pts[p][0], pts[i][1] - pts[p][1], d)
            for i, p in enumerate(parents)]


def _wedge(n: int, bx: float, by: float) -> list:
    """n places in rows behind the origin: row r (1, 2, ...) at r * bx, its r + 1 places from
    the right (r * by, by < 0) to the left, 2 |by| apart."""
    out, r = [], 1
    while len(out) < n:
        out += [(r * bx, r * by - 2 * j * by) for j in range(r + 1)][:n - len(out)]
        r += 1
    return out


def _tidy(parents, row: float, spacing: float) -> list:
    """A layered tidy drawing: depth d at x = d * row; leaves ``spacing`` apart in depth-first
    order, right to left; every other robot centred over its followers; the root at the origin."""
    from .direct import topological_order

    children = [[] for _ in parents]
    for i, p in enumerate(parents):
        if p >= 0:
            children[p].append(i)
    depth, y = depth_of(parents), [0.0] * len(parents)
    order = topological_order(parents)
    leaf = 0
    for i in order:
        if not children[i]:
            y[i] = leaf * spacing
            leaf += 1
    for i in reversed(order):
        if children[i]:
            y[i] = sum(y[c] for c in children[i]) / len(children[i])
    root = order[0]
    return [(depth[i] * row, y[i] - y[root]) for i in range(len(parents))]


def check(parents, geometries, d: float, names, min_spacing: float = MIN_SPACING,
          max_amplification: float = MAX_AMPLIFICATION) -> list[tuple[float, float]]:
    """The places of a formation that can be held, else ValueError in one line saying why:
    a geometry that places no robot, two robots closer than ``min_spacing`` in the formation's
    shape, or a robot the root's accelerations reach amplified more than ``max_amplification``
    (string stability, module doc)."""
    for i, g in enumerate(geometries):
        if parents[i] >= 0 and not (math.isfinite(g.L_d) and math.isfinite(g.psi_d) and g.L_d > 0):
            raise ValueError(f"{names[i]}: separation {g.L_d!r} m and bearing {g.psi_d!r} rad do not place it")
    amp = amplification(parents, geometries)
    worst = max(range(len(parents)), key=amp.__getitem__)
    if amp[worst] > max_amplification:
        levels = depth_of(parents)[worst]
        raise ValueError(f"{names[worst]}: the leader's accelerations reach it amplified about {amp[worst]:.3g} "
                         f"times (the product of 1 + L / {LEVER:g} m over its {levels} leader-follower levels), "
                         f"above max_amplification {max_amplification:g}: separation-bearing following is not string "
                         f"stable (a chain of 6 closes two robots to 0.31 m, a chain of 10 diverges at t = 0.12 s); "
                         f"use fewer levels (a star) or shorter separations, or raise [formation] max_amplification "
                         f"to study it")
    pts = places(parents, geometries, d)
    dist, i, j = closest_pair(pts)
    if dist < min_spacing:
        raise ValueError(f"{names[i]} and {names[j]} are placed {dist:.3g} m apart in the formation (at "
                         f"({pts[i][0]:.3g}, {pts[i][1]:.3g}) and ({pts[j][0]:.3g}, {pts[j][1]:.3g}) m from the "
                         f"leader), less than min_spacing {min_spacing:g} m: give them other separations or bearings")
    return pts
