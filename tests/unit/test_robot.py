"""Robot kinematics, dynamics, friction, wheel conversion and separation-bearing geometry
against analytic facts (Paper I eqs. 1-4)."""

import math

import numpy as np
import pytest

from formation_law.cart import cart_step, cart_velocity
from formation_law.params import CartProfile, RobotParams
from formation_law.robot import (
    follower_kinematics,
    follower_pose_at,
    friction,
    plant_step,
    robot_force,
    robot_velocity,
    separation_bearing,
    wheel_speeds,
    wheel_torques,
)

P = RobotParams()


def test_friction_values():
    # mu1 sgn(v) + mu2 v with the smooth sign: tanh(0.5 / 1e-3) = 1 to double precision
    np.testing.assert_allclose(friction(0.5, -0.2, P), (0.2 + 0.2 * 0.5, -0.2 - 0.2 * 0.2), rtol=0, atol=1e-15)
    assert friction(0.0, 0.0, P) == (0.0, 0.0)
    # inside the smoothing band the sign is tanh(x / eps)
    np.testing.assert_allclose(friction(1e-3, 0, P)[0], 0.2 * math.tanh(1.0) + 0.2e-3, rtol=1e-15)
    exact = RobotParams(exact_sign=True)
    assert friction(1e-13, -1e-13, exact) == (0.2 + 0.2e-13, -0.2 - 0.2e-13)


def _hold(x, tau, n, h=0.01):
    for _ in range(n):
        x = plant_step(x, tau, h, P)
    return x


def test_straight_path_at_friction_equilibrium():
    # tau = F(V) keeps V constant (eq. 1): the controlled point moves on a straight line
    v = 0.8
    x = _hold((1.0, 2.0, 0.3, v, 0.0), friction(v, 0.0, P), 1000)
    np.testing.assert_allclose(x, (1.0 + v * 10 * math.cos(0.3), 2.0 + v * 10 * math.sin(0.3), 0.3, v, 0.0),
                               atol=1e-9)


def test_circular_path():
    # constant (v, w): the axle centre turns on radius v / w, the controlled point on
    # radius sqrt((v / w)^2 + d^2), both about the same centre
    v, w = 0.8, 0.4
    x0 = (0.0, 0.0, 0.0, v, w)
    ax0 = (-P.d, 0.0)
    centre = (ax0[0], ax0[1] + v / w)
    radius = math.hypot(v / w, P.d)
    x = x0
    for _ in range(20):
        x = _hold(x, friction(v, w, P), 50)
        assert math.hypot(x[0] - centre[0], x[1] - centre[1]) == pytest.approx(radius, abs=1e-9)
    assert x[2] == pytest.approx(w * 10.0, abs=1e-9)


def test_wheel_conversions():
    assert wheel_speeds(0.8, 0.0, P) == pytest.approx((10.0, 10.0))
    wr, wl = wheel_speeds(0.8, 0.5, P)
    assert robot_velocity(wr, wl, P) == pytest.approx((0.8, 0.5), abs=1e-15)
    tr, tl = wheel_torques(3.0, 1.0, P)
    assert robot_force(tr, tl, P) == pytest.approx((3.0, 1.0), abs=1e-15)
    # pure force: equal torques, F r / 2 each
    assert wheel_torques(2.0, 0.0, P) == pytest.approx((0.08, 0.08))


def test_separation_bearing_round_trip():
    leader = (3.0, -1.0, 0.7)
    f = follower_pose_at(leader, 2.0, math.radians(-120), 0.1, P)
    L, psi = separation_bearing(leader, f, P)
    assert L == pytest.approx(2.0, abs=1e-14)
    assert psi == pytest.approx(math.radians(-120), abs=1e-14)


def test_follower_kinematics_eq4_matches_global_geometry():
    # two robots integrated in global coordinates; L, Psi measured from the geometry; their
    # rates by central differences equal eq. (4)
    lead = (0.0, 0.0, 0.2, 0.7, 0.3)
    fol = (*follower_pose_at(lead, 2.1, -2.0, 0.4, P), 0.9, -0.2)
    tl, tf = (1.0, 0.5), (2.0, -0.3)
    h = 1e-5
    lm, fm = plant_step(lead, tl, -h, P), plant_step(fol, tf, -h, P)
    lp, fp = plant_step(lead, tl, h, P), plant_step(fol, tf, h, P)
    (L1, p1), (L2, p2) = separation_bearing(lm, fm, P), separation_bearing(lp, fp, P)
    L, psi = separation_bearing(lead, fol, P)
    dL, dpsi, dth = follower_kinematics(L, psi, fol[2], fol[3], fol[4], lead[2], lead[3], lead[4], P.d)
    assert dL == pytest.approx((L2 - L1) / (2 * h), abs=1e-6)
    assert dpsi == pytest.approx((p2 - p1) / (2 * h), abs=1e-6)
    assert dth == fol[4]


def test_cart_exact_against_fine_integration():
    prof = CartProfile()
    s, t, h = (0.0, 0.0, 0.0), 0.0, 0.01
    while t < 60.0 - 1e-9:
        s = cart_step(s, t, h, prof)
        t += h
    # fine Euler-free check: integrate the unicycle with RK4 at 1 ms and exact switch times
    x = np.zeros(3)
    tt, dt = 0.0, 1e-3
    for _ in range(60000):
        def f(state, tm):
            v, w = cart_velocity(tm, prof)
            return np.array([v * math.cos(state[2]), v * math.sin(state[2]), w])
        mid = tt + dt / 2
        k1 = f(x, mid)
        k2 = f(x + dt / 2 * k1, mid)
        k3 = f(x + dt / 2 * k2, mid)
        k4 = f(x + dt * k3, mid)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        tt += dt
    np.testing.assert_allclose(s, x, atol=1e-8)
    assert s[2] == pytest.approx(0.15 * 15 - 0.15 * 15, abs=1e-12)  # both turns cancel
