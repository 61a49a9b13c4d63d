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


def tracking_control(s, p: AuxParams):
    """U_aux of eq. (21) with e, e_dot, r of eqs. (22)-(24)."""
    lam, k_v = p.lam, p.k_v
    u = []
    for i, (m, b, k) in enumerate(((p.m_lsmd, p.b_lsmd, p.k_lsmd), (p.J_tsmd, p.b_tsmd, p.k_tsmd))):
        z1, z2, z1r, z2r = s[i], s[2 + i], s[4 + i], s[6 + i]
        e, ed = z1r - z1, z2r - z2
        r = ed + lam * e
        z2r_dot = -k / m * z1r  # eq. (19), undamped
        u.append(k / m * z1 + b / m * z2 + z2r_dot + lam * ed + k_v * r)
    return u


def aux_derivative(s, acc, acc_model, p: AuxParams):
    """ds/dt: ``acc`` the true robot acceleration (drives eq. 20), ``acc_model`` the
    observer's M^-1 (tau_hat - F(V_hat)) (eq. 26)."""
    u = tracking_control(s, p)
    la = p.l_aux
    out = [0.0] * 12
    for i, (m, b, k) in enumerate(((p.m_lsmd, p.b_lsmd, p.k_lsmd), (p.J_tsmd, p.b_tsmd, p.k_tsmd))):
        z1, z2, z1r, z2r, z1h, z2h = s[i], s[2 + i], s[4 + i], s[6 + i], s[8 + i], s[10 + i]
        bm, km = -b / m, k / m  # -B/M and K/M as the equations divide them
        out[i] = z2
        out[2 + i] = bm * z2 - km * z1 + acc[i] + u[i]  # eq. (20)
        out[4 + i] = z2r
        out[6 + i] = -k / m * z1r  # eq. (19)
        # eq. (26): observer with output injection L_aux (Z_hat - Z)
        out[8 + i] = z2h - la * (z1h - z1)
        out[10 + i] = bm * z2h - km * z1h + acc_model[i] + u[i] - la * (z2h - z2)
    return out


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
        self.s = rk4(aux_derivative, self.s, h, tuple(acc), am, self.p)
