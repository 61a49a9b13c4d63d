"""Auxiliary covert-attack detector, Paper II eqs. (15)-(28).

A linear (LSMD) and a torsional (TSMD) spring-mass-damper ride on the chassis and are driven
by the robot's TRUE acceleration (they physically sit on it; the attacker does not know them,
Assumption 5). Each tracks an undamped reference oscillator (eq. 19) with a filtered-tracking-
error controller (eqs. 21-24). Its observer (eq. 26) uses the commanded torque and the
friction at the robot's ESTIMATED velocity; the residual Z_hat - Z detects a covert attack.

State s = (z1 (2), z2 (2), z1_r (2), z2_r (2), z1_hat (2), z2_hat (2)): positions [m, rad] and
rates [m/s, rad/s] of the LSMD/TSMD, of the reference, and of the observer.
"""

from __future__ import annotations

import math

from .params import AuxParams, RobotParams
from .robot import friction, rk4


def _channels(p: AuxParams) -> tuple:
    """Per channel (LSMD, TSMD): K/M, B/M and -B/M, as the equations divide them."""
    return tuple((k / m, b / m, -b / m) for m, b, k in ((p.m_lsmd, p.b_lsmd, p.k_lsmd), (p.J_tsmd, p.b_tsmd, p.k_tsmd)))


def _derivative(s, acc, acc_model, lam, k_v, la, ch):
    """:func:`aux_derivative` with the constants of :func:`_channels` given (the hot loop:
    both channels written out, the same operations in the same order)."""
    z1a, z1b, z2a, z2b, z1ra, z1rb, z2ra, z2rb, z1ha, z1hb, z2ha, z2hb = s
    (kma, bpa, bma), (kmb, bpb, bmb) = ch
    # eq. (21) with e, e_dot, r of eqs. (22)-(24); eq. (19) undamped (-K/M is -(K/M) exactly)
    eda, edb = z2ra - z2a, z2rb - z2b
    ra, rb = eda + lam * (z1ra - z1a), edb + lam * (z1rb - z1b)
    z2r_dot_a, z2r_dot_b = -kma * z1ra, -kmb * z1rb
    ua = kma * z1a + bpa * z2a + z2r_dot_a + lam * eda + k_v * ra
    ub = kmb * z1b + bpb * z2b + z2r_dot_b + lam * edb + k_v * rb
    return [z2a, z2b,
            bma * z2a - kma * z1a + acc[0] + ua, bmb * z2b - kmb * z1b + acc[1] + ub,  # eq. (20)
            z2ra, z2rb, z2r_dot_a, z2r_dot_b,
            # eq. (26): observer with output injection L_aux (Z_hat - Z)
            z2ha - la * (z1ha - z1a), z2hb - la * (z1hb - z1b),
            bma * z2ha - kma * z1ha + acc_model[0] + ua - la * (z2ha - z2a),
            bmb * z2hb - kmb * z1hb + acc_model[1] + ub - la * (z2hb - z2b)]


def aux_derivative(s, acc, acc_model, p: AuxParams):
    """ds/dt: ``acc`` the true robot acceleration (drives eq. 20), ``acc_model`` the
    observer's M^-1 (tau_hat - F(V_hat)) (eq. 26)."""
    return _derivative(s, acc, acc_model, p.lam, p.k_v, p.l_aux, _channels(p))


def aux_initial_state(p: AuxParams):
    """All at rest except the reference oscillators, which start at their amplitude."""
    return (0.0, 0.0, 0.0, 0.0, p.ref_amp_lsmd, p.ref_amp_tsmd, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def model_acceleration(tau_hat, v_hat, rp: RobotParams):
    """M^-1 (tau_hat - F(V_hat)): the acceleration the auxiliary observer assumes (eq. 26)."""
    fv, fw = friction(v_hat[0], v_hat[1], rp)
    return ((tau_hat[0] - fv) / rp.m, (tau_hat[1] - fw) / rp.I)


def aux_residual(s):
    """Z_hat - Z (4 components) of eq. (27)."""
    return (s[8] - s[0], s[9] - s[1], s[10] - s[2], s[11] - s[3])


def aux_tracking_error(s, p: AuxParams):
    """Filtered tracking error r_aux of eq. (24), both channels."""
    return tuple((s[6 + i] - s[2 + i]) + p.lam * (s[4 + i] - s[i]) for i in range(2))


class AuxDetector:
    """The auxiliary system, its tracking controller, observer and residual detector."""

    def __init__(self, p: AuxParams, robot: RobotParams, delay_tau: int = 0, delay_vel: int = 0):
        self.p, self.robot = p, robot
        self.s = aux_initial_state(p)
        self.alarm_time = -1.0
        if delay_tau < 0 or delay_vel < 0:
            raise ValueError(f"delays must be >= 0 steps, got {delay_tau}, {delay_vel}")
        # known delays (portable mode): the acceleration input is that of ``delay_tau`` torque
        # samples and ``delay_vel`` velocity samples ago; pair it with those
        self.delay_tau, self.delay_vel = int(delay_tau), int(delay_vel)
        self.tau_hist: list = [(0.0, 0.0)] * self.delay_tau  # no torque before the first sample
        self.vel_hist: list = []

    def get_state(self) -> dict:
        return {"s": list(self.s), "alarm_time": self.alarm_time, "tau_hist": [list(t) for t in self.tau_hist],
                "vel_hist": [list(v) for v in self.vel_hist]}

    def set_state(self, st: dict) -> None:
        self.s = tuple(st["s"])
        self.alarm_time = float(st["alarm_time"])
        self.tau_hist = [tuple(t) for t in st["tau_hist"]]
        self.vel_hist = [tuple(v) for v in st["vel_hist"]]

    def _delayed(self, tau_hat, v_hat):
        """The (torque, velocity) samples the acceleration input belongs to."""
        if self.delay_tau:
            self.tau_hist.append(tuple(tau_hat))
            tau_hat = self.tau_hist.pop(0)
        if self.delay_vel:
            if not self.vel_hist:  # before the first sample: the first one
                self.vel_hist = [tuple(v_hat)] * self.delay_vel
            self.vel_hist.append(tuple(v_hat))
            v_hat = self.vel_hist.pop(0)
        return tau_hat, v_hat

    def residual_norm(self) -> float:
        return math.sqrt(sum(a * a for a in aux_residual(self.s)))

    def step(self, t: float, h: float, acc, tau_hat, v_hat) -> None:
        if self.alarm_time < 0.0 and t >= self.p.arm_time and self.residual_norm() > self.p.threshold:
            self.alarm_time = t
        if self.delay_tau or self.delay_vel:
            tau_hat, v_hat = self._delayed(tau_hat, v_hat)
        am = model_acceleration(tau_hat, v_hat, self.robot)
        p = self.p
        self.s = rk4(_derivative, self.s, h, acc, am, p.lam, p.k_v, p.l_aux, _channels(p))
