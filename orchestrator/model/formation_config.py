"""``[formation]`` of a scenario: the generated formation's size, topology and geometry.

Every follower gets a place of its own from the topology (:mod:`formation_law.layout`); a
``[formation.followers.<robot>]`` table gives one its own separation [m] and bearing [deg]
(Paper I eq. 3, to its leader). A formation whose places stack two robots (closer than
``min_spacing``) or that amplifies the leader's accelerations more than ``max_amplification``
down a path of followers (string stability) is refused in one line that says why.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from cosim_core import checks
from cosim_core.errors import ScenarioError
from formation_law import layout
from formation_law.params import FormationGeometry, RobotParams
from orchestrator.model.formation import ACCEL_SOURCES, TOPOLOGIES, robot_names, tree_parents

MAX_ROBOTS = 500  # of a generated formation
opt, real = checks.opt, checks.real


@dataclass(frozen=True)
class FormationConfig:
    """``[formation]``: the generated system (when the scenario names no ``system`` file)."""

    robots: int = opt(3, checks.whole(1, MAX_ROBOTS))
    topology: str = opt("right-wing", checks.one_of(*TOPOLOGIES))
    branching: int = opt(2, checks.whole(1, 20))
    accel_source: str = opt("true", checks.one_of(*ACCEL_SOURCES))  # what a leader forwards
    # portable mode: no output depends on an input (a one-sample delay per component), for
    # masters that do not resolve feedthrough (orchestrator/model/formation.py, portable_delays)
    portable: bool = opt(False, checks.flag)
    # the leader's accelerations amplified along a path, prod(1 + L / 2 m) (string stability, formation_law.layout)
    max_amplification: float = opt(layout.MAX_AMPLIFICATION, real(1.0, 1e300))
    min_spacing: float = opt(layout.MIN_SPACING, real(0.0, 1e3))  # [m] between two robots' places
    # ((robot, separation [m] or None, bearing [deg] or None), ...): [formation.followers.<robot>]
    followers: tuple = ()

    def parents(self) -> list[int]:
        return tree_parents(self.robots, self.topology, self.branching)

    def geometries(self, where: str) -> list:
        """Each robot's geometry to its leader (None for the leader): the topology's place, or
        the follower's own; checked (:func:`formation_law.layout.check`), else ScenarioError
        in one line naming ``where``."""
        parents = self.parents()
        names = robot_names(parents)
        d = RobotParams().d
        geoms = layout.topology_geometries(parents, self.topology, FormationGeometry(), d)
        for robot, sep, bearing in self.followers:
            if robot not in names or parents[names.index(robot)] < 0:
                followers = ", ".join(n for n, p in zip(names, parents) if p >= 0) or "none"
                raise ScenarioError(f"{where} [formation.followers.{robot}]: no follower named {robot!r} "
                                    f"(followers: {followers})")
            i = names.index(robot)
            geoms[i] = FormationGeometry(L_d=geoms[i].L_d if sep is None else sep,
                                         psi_d=geoms[i].psi_d if bearing is None else math.radians(bearing))
        try:
            layout.check(parents, geoms, d, names, self.min_spacing, self.max_amplification)
        except ValueError as exc:
            raise ScenarioError(f"{where} [formation]: {exc}") from None
        return geoms


def formation_table(where: str, table, base: FormationConfig | None = None) -> FormationConfig:
    """``[formation]`` (a TOML table or a dict from Python), over ``base``; every error names
    ``where`` and the key."""
    if not isinstance(table, dict):
        raise ScenarioError(f"{where} [formation]: must be a table, got {type(table).__name__}")
    own = dict(table)
    followers = own.pop("followers", None)
    cfg = checks.typed_table(FormationConfig, own, f"{where} [formation]")
    if base is not None:
        cfg = dataclasses.replace(base, **{k: getattr(cfg, k) for k in own})
    if followers is not None:
        cfg = dataclasses.replace(cfg, followers=_followers(where, followers))
    return cfg


def _followers(where: str, tables) -> tuple:
    if not isinstance(tables, dict):
        raise ScenarioError(f"{where} [formation.followers]: must be tables [formation.followers.<robot>]")
    out = []
    for robot, t in tables.items():
        w = f"{where} [formation.followers.{robot}]"
        checks.safe_name(robot, f"{w} robot", ScenarioError)
        if not isinstance(t, dict) or not t or set(t) - {"separation", "bearing"}:
            raise ScenarioError(f"{w}: expected separation = <m> and/or bearing = <deg>, got {t!r}")
        sep = real(0.0, 1e4, lo_open=True)(t["separation"], f"{w} separation", ScenarioError) \
            if "separation" in t else None
        bearing = real(-360.0, 360.0)(t["bearing"], f"{w} bearing", ScenarioError) if "bearing" in t else None
        out.append((robot, sep, bearing))
    return tuple(out)
