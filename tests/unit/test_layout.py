"""Where the generator puts each robot (formation_law.layout): every follower a place of its own,
the thesis's geometry where the thesis has one, and the refusals of a formation that stacks
robots or cannot be held. Places are checked against the robots' initial poses, which
formation_law.direct computes on its own path (follower_pose_at, from the leader's axle)."""

import math

import pytest

from formation_law import layout
from formation_law.direct import DirectFormation, InitialErrors, initial_poses
from formation_law.params import FormationGeometry, RobotParams
from orchestrator.model.formation import robot_names, tree_parents

pytestmark = pytest.mark.unit
THESIS = FormationGeometry()
NO_ERRORS = InitialErrors(leader=(0.0, 0.0, 0.0), separation=0.0, bearing=0.0, heading=0.0)


@pytest.mark.parametrize("topology", ["right-wing", "chain", "star", "tree"])
@pytest.mark.parametrize("n", [2, 3, 5, 10, 30])
def test_every_robot_has_a_place_of_its_own(topology, n):
    parents = tree_parents(n, topology, 2)
    geoms = layout.topology_geometries(parents, topology, THESIS, RobotParams().d)
    pts = layout.places(parents, geoms, RobotParams().d)
    poses = initial_poses(parents, geoms, RobotParams(), NO_ERRORS)  # headings 0: the root's frame
    for (x, y), (px, py, th) in zip(pts, poses):
        assert math.isclose(x, px, abs_tol=1e-12) and math.isclose(y, py, abs_tol=1e-12) and th == 0.0
    dist, i, j = layout.closest_pair(pts)
    assert dist >= 1.4 - 1e-9, (topology, n, i, j)  # rows 1.4 m apart, places in a row 3.46 m


def test_the_thesis_geometry_where_the_thesis_has_one():
    d = RobotParams().d
    for topology in ("right-wing", "chain"):
        assert layout.topology_geometries(tree_parents(4, topology), topology, THESIS, d)[1:] == [THESIS] * 3
    for topology in ("star", "tree"):
        g = layout.topology_geometries(tree_parents(3, topology, 2), topology, THESIS, d)
        assert math.isclose(g[1].L_d, 2.0, rel_tol=1e-12) and math.isclose(g[1].psi_d, THESIS.psi_d, rel_tol=1e-12)
        assert math.isclose(g[2].L_d, 2.0, rel_tol=1e-12) and math.isclose(g[2].psi_d, -THESIS.psi_d, rel_tol=1e-12)


def test_the_amplification_of_a_chain_doubles_per_level():
    parents = tree_parents(10, "chain")
    amp = layout.amplification(parents, [None] + [THESIS] * 9)
    assert amp == [2.0 ** k for k in range(10)]


def test_a_stacked_or_unstable_formation_is_refused_in_one_line():
    d, parents = RobotParams().d, tree_parents(3, "star")
    with pytest.raises(ValueError, match=r"^f1 and f2 are placed 0 m apart .* less than min_spacing 1 m"):
        layout.check(parents, [None, THESIS, THESIS], d, robot_names(parents))
    parents = tree_parents(10, "chain")
    with pytest.raises(ValueError, match=r"^f9: the leader's accelerations reach it amplified about 512 times .* "
                                         r"9 leader-follower levels"):
        layout.check(parents, [None] + [THESIS] * 9, d, robot_names(parents))
    assert layout.check(parents, [None] + [THESIS] * 9, d, robot_names(parents), max_amplification=512)
    with pytest.raises(ValueError, match="f1: separation 0.0 m"):
        layout.check([-1, 0], [None, FormationGeometry(0.0, 1.0)], d, ["leader", "f1"])


def test_a_follower_straight_behind_its_leader_holds():
    """Bearing 180 deg: the measured bearing wraps at +-pi while the follower weaves behind; the
    observer takes it within pi of its estimate. It diverged at t = 19.28 s (math domain error)."""
    f = DirectFormation([-1, 0], geometries=[None, FormationGeometry(2.0, math.pi)])
    t, h = 0.0, 0.01
    for _ in range(3000):
        f.step(t, h)
        t += h
    x = f.robots[1].x
    assert all(map(math.isfinite, x)) and abs(x[3]) < 2.0


def test_the_closest_approach_of_two_robots_crossing_is_the_analytic_one():
    """a = (t - 5, 0), b = (0, t - 4): |a - b| = sqrt((t-5)^2 + (t-4)^2), least at t = 4.5,
    sqrt(0.5) m; a third robot far away; the row budget taking every k-th row says so."""
    import numpy as np

    from orchestrator.report.analysis import closest_approach

    t = np.round(np.arange(0, 10.0001, 0.05), 10)
    cols = {"a.plant.pose.x": t - 5, "a.plant.pose.y": 0 * t, "b.plant.pose.x": 0 * t, "b.plant.pose.y": t - 4,
            "c.plant.pose.x": 0 * t + 100, "c.plant.pose.y": 0 * t}

    class Result:  # the two things closest_approach reads of a run's result
        time = t

        @staticmethod
        def column(name):
            return cols[name]

    ca = closest_approach(Result, ["a", "b", "c"])
    assert ca["robots"] == ["a", "b"] and ca["t"] == 4.5 and ca["every_row"] == 1
    assert math.isclose(ca["distance"], math.sqrt(0.5), rel_tol=1e-12)
    coarse = closest_approach(Result, ["a", "b", "c"], budget=len(t))  # 3 pairs: every 3rd row
    assert coarse["every_row"] == 3 and coarse["distance"] >= ca["distance"]
