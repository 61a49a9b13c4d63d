"""Control law, observer, detector, FLNN and auxiliary system against analytic facts and the
thesis's claims (Paper I eqs. 5-49, Paper II eqs. 15-28)."""

import math

import numpy as np
import pytest

from formation_law.attack import Attacker, actuator_attack
from formation_law.aux import AuxDetector, aux_tracking_error
from formation_law.cart import cart_step
from formation_law.control import (
    FLNN,
    FOLLOWER,
    LEADER,
    ControllerObserver,
    ControllerParams,
    full_state_control,
    observer_derivative,
)
from formation_law.direct import DirectFormation, InitialErrors
from formation_law.params import AttackParams, AuxParams, CartProfile, FLNNParams, RobotParams
from formation_law.robot import friction, plant_step

CP = ControllerParams()


def test_leader_with_zero_error_stays_at_zero():
    # robot on the cart, heading and velocity equal to the cart's, observer exact: the
    # backstepping control keeps every tracking error at zero (Lemma 1)
    prof = CartProfile(w_segments=())
    v = 0.8
    cart = (0.0, 0.0, 0.0)
    x = (0.0, 0.0, 0.0, v, 0.0)
    co = ControllerObserver(LEADER, CP, (*x, 0.0))
    for k in range(3000):
        t = k * 0.01
        ref = (*cart, v, 0.0, 0.0, 0.0)
        out = co.evaluate(x, ref)
        assert max(abs(e) for e in out["terms"].e) < 1e-10
        assert out["tau_cmd"] == pytest.approx(friction(v, 0.0, CP.robot), abs=1e-9)
        co.step(t, 0.01, x, ref, out)
        x = plant_step(x, out["tau_cmd"], 0.01, CP.robot)
        cart = cart_step(cart, t, 0.01, prof)
    assert x[0] == pytest.approx(v * 30.0, abs=1e-9)


def _fd_check(role, z, y, ref, ref_rate):
    """Analytic d(V_c)/dt against a central difference along the observer's trajectory."""
    from formation_law.control import TERMS, injection

    inj = injection(z, y, CP.gains)
    terms = TERMS[role](z, inj, ref, CP)
    dz = observer_derivative(z, role, terms.tau, inj, ref, (0.0, 0.0), CP)
    h = 1e-6
    zp = tuple(a + h * b for a, b in zip(z, dz))
    zm = tuple(a - h * b for a, b in zip(z, dz))
    rp = tuple(a + h * b for a, b in zip(ref, ref_rate))
    rm = tuple(a - h * b for a, b in zip(ref, ref_rate))
    vp, vm = TERMS[role](zp, inj, rp, CP).vc, TERMS[role](zm, inj, rm, CP).vc
    num = ((vp[0] - vm[0]) / (2 * h), (vp[1] - vm[1]) / (2 * h))
    np.testing.assert_allclose(terms.vc_dot, num, rtol=1e-6, atol=1e-7)


def test_analytic_control_velocity_derivative_leader():
    z = (0.3, -0.2, 0.1, 0.7, 0.05, 0.12)
    y = (0.31, -0.21, 0.11, 0.69, 0.06)
    ref = (1.0, 0.5, 0.2, 0.8, 0.15, 0.0, 0.0)
    vr, th = ref[3], ref[2]
    _fd_check(LEADER, z, y, ref, (vr * math.cos(th), vr * math.sin(th), ref[4], 0.0, 0.0, 0.0, 0.0))


def test_analytic_control_velocity_derivative_follower():
    z = (2.1, -2.0, 0.1, 0.7, 0.05, 0.12)
    y = (2.05, -2.05, 0.11, 0.69, 0.06)
    ref = (0.2, 0.8, 0.15, 0.1, -0.2)
    _fd_check(FOLLOWER, z, y, ref, (ref[2], ref[3], ref[4], 0.0, 0.0))


def test_full_state_law_is_observer_law_without_injection():
    x, thR = (0.3, -0.2, 0.1, 0.7, 0.05), 0.12
    ref = (1.0, 0.5, 0.2, 0.8, 0.15, 0.0, 0.0)
    a = full_state_control(LEADER, x, thR, ref, CP)
    co = ControllerObserver(LEADER, CP, (*x, thR))
    b = co.evaluate(x, ref)["terms"]  # y = x_hat: zero injection
    assert a == b


def _formation(attacks=None, **kw):
    f = DirectFormation([-1, 0, 1], attacks or {}, **kw)
    res = np.zeros((15001, 3))
    aux = np.zeros((15001, 3))
    for k in range(15001):
        t = k * 0.01
        f.evaluate(t)
        for i, rb in enumerate(f.robots):
            res[k, i] = rb.out["ev"]["residual_norm"]
            aux[k, i] = rb.aux.residual_norm()
        if k < 15000:
            f.step(t, 0.01)
    return f, res, aux


@pytest.fixture(scope="module")
def attack_free():
    return _formation()


def test_attack_free_residual_decays(attack_free):
    # Theorem 2: the residual converges; from its initial value (the observer's initial error)
    # to round-off-level after the transients
    _, res, aux = attack_free
    t = np.arange(15001) * 0.01
    init = np.linalg.norm(InitialErrors().observer)
    np.testing.assert_allclose(res[0], init, rtol=1e-12)
    assert res[t >= 140].max() < 1e-9
    assert aux[t >= 10].max() < 1e-9


def test_attack_free_tracking_converges(attack_free):
    f, _, _ = attack_free
    for rb in f.robots:
        assert max(abs(e) for e in rb.out["ev"]["terms"].e) < 1e-6


def test_fdi_attack_raises_only_the_attacked_residual():
    a = AttackParams(mode=1, onset=80.0, offset_v=4.0, offset_w=1.0, amp_v=0.1, amp_w=0.1, freq_v=0.5, freq_w=0.5)
    f, res, _ = _formation({1: a})
    t = np.arange(15001) * 0.01
    assert res[(t >= 80) & (t <= 81), 1].max() > 0.1
    assert f.robots[1].ctrl.alarm_time == pytest.approx(80.0, abs=0.1)
    assert f.robots[0].ctrl.alarm_time < 0 and f.robots[2].ctrl.alarm_time < 0


def test_thesis_attack_profiles():
    lead = AttackParams(mode=1, onset=90, offset_v=2, offset_w=0.5, amp_v=1, freq_v=2, amp_w=2, freq_w=5)
    assert actuator_attack(89.99, lead) == (0.0, 0.0)
    t = 91.3
    assert actuator_attack(t, lead) == pytest.approx((2 + math.sin(2 * t), 0.5 + 2 * math.sin(5 * t)), abs=1e-15)
    covert = AttackParams(mode=2, onset=90, duration=2, offset_v=0.5, offset_w=1)
    assert actuator_attack(91.99, covert) == (0.5, 1.0)
    assert actuator_attack(92.0, covert) == (0.0, 0.0)


def test_covert_virtual_robot_is_the_unattacked_plant():
    # eq. (11): the sensors report a copy of the robot driven by the commanded torque only
    p = AttackParams(mode=2, onset=1.0, duration=0.5, offset_v=0.5, offset_w=1.0, sensor_onset=1.0)
    att = Attacker(p, RobotParams())
    x_true = x_model = (0.0, 0.0, 0.0, 0.5, 0.0)
    for k in range(300):
        t = k * 0.01
        tau = (1.0 + 0.1 * math.sin(t), 0.2)
        s = att.sensors(t, (*x_true, 0.0, 0.0), (0.0, 0.0, 0.0))
        if t >= 1.0:
            assert s[:5] == pytest.approx(x_model, abs=1e-15)
        att.step(t, 0.01, tau, (*x_true, 0.0, 0.0))
        x_true = plant_step(x_true, att.torque(t, tau), 0.01, RobotParams())
        x_model = plant_step(x_model, tau, 0.01, RobotParams())
    assert abs(x_true[2] - x_model[2]) > 0.1  # the true robot went elsewhere


def test_flnn_weight_step_is_exact_solution():
    nn = FLNN(LEADER, FLNNParams())
    rp = RobotParams()
    W = np.random.RandomState(3).normal(size=(nn.p.n_basis, 2))
    phi = nn.basis((1, 2, 0.3, 0.8, 0.1), (1.1, 2.1, 0.2, 0.8, 0.15), (0.01, 0, 0, 0.02, -0.01))
    err = (0.3, -0.2)
    exact = nn.weight_step(W, phi, err, 0.5, rp)
    # fine explicit integration of eq. (48)
    Wn, dt = W.copy(), 1e-5
    for _ in range(50000):
        Wn = Wn + dt * (-nn.p.F * np.outer(phi, (err[0] / rp.m, err[1] / rp.I)) - nn.p.kappa * nn.p.F * Wn)
    np.testing.assert_allclose(exact, Wn, atol=2e-5)
    assert phi[0] == 1.0 and np.all((phi[1:] > 0) & (phi[1:] < 1))


def test_aux_tracks_its_reference_without_attack():
    # eq. (30): with no acceleration r_aux decays as exp(-K_v t)
    det = AuxDetector(AuxParams(), RobotParams())
    for k in range(2000):
        det.step(k * 0.01, 0.01, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert max(abs(r) for r in aux_tracking_error(det.s, det.p)) < 1e-7
    assert det.residual_norm() < 1e-12


def test_aux_filtered_error_under_constant_acceleration():
    # eq. (25): dr/dt = -K_v r - a  =>  r -> -a / K_v for a constant acceleration a
    p = AuxParams()
    det = AuxDetector(p, RobotParams())
    a = (0.1, -0.05)
    for k in range(2000):
        det.step(k * 0.01, 0.01, a, (0.0, 0.0), (0.0, 0.0))
    np.testing.assert_allclose(aux_tracking_error(det.s, p), (-a[0] / p.k_v, -a[1] / p.k_v), atol=1e-7)
    # the observer was told nothing of a: its residual saw it
    assert det.residual_norm() > 1e-3
