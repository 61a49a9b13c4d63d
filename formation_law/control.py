"""Observer-based backstepping control, residual detector and FLNN mitigation (Paper I).

One controller-observer per robot. Its state z = (x_hat (5), theta_R_hat) is the observer
estimate of the robot's measured state and the observer's dynamic reference orientation.

Leader (role "leader"): y = (X, Y, theta, v, w) of the robot (eq. 1),
ref = (X_r, Y_r, theta_r, v_r, w_r, dv_r/dt, dw_r/dt) of the reference cart (eq. 2).
Follower (role "follower"): y = (L, Psi, theta, v, w) (eq. 4),
ref = (theta_l, v_l, w_l, dv_l/dt, dw_l/dt) forwarded by its leader (Assumption 6).

Discrete implementation (sample-and-hold at the communication step h): at t_k the
controller computes tau_hat_k (eq. 31) from z_k and (y_k, ref_k); tau_hat_k, the observer's
output injection L (x_hat_k - y_k) and ref_k are held over [t_k, t_k + h] while z is
integrated with RK4. The time derivative of the control velocity (eq. 32) is analytic along
the observer's trajectory (NOTES), not a numerical difference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .params import ControlGains, DetectorParams, FLNNParams, FormationGeometry, RobotParams
from .robot import follower_kinematics, friction, kinematics, rk4, wrap_angle

LEADER = "leader"
FOLLOWER = "follower"


@dataclass(frozen=True)
class ControllerParams:
    robot: RobotParams = RobotParams()
    gains: ControlGains = ControlGains()
    geometry: FormationGeometry = FormationGeometry()
    detector: DetectorParams = DetectorParams()
    flnn: FLNNParams = FLNNParams()


class ControlTerms(NamedTuple):
    """Everything the control law computes at one instant (for outputs and the step); a
    named tuple: built at every evaluation, faster than a frozen dataclass."""

    e: tuple  # (e1_hat, e2_hat, e3_hat) eq. (20)
    vc: tuple  # V_c_hat eq. (26)/(27)
    vc_dot: tuple  # d V_c_hat / dt along the observer
    u: tuple  # u_hat eq. (32)
    tau: tuple  # tau_hat eq. (31)
    thR_dot: float  # eq. (21)/(22)


# --- leader ------------------------------------------------------------------------------


def _leader_errors(xh, thR, ref):
    X, Y, th = xh[0], xh[1], xh[2]
    c, s = math.cos(th), math.sin(th)
    dx, dy = ref[0] - X, ref[1] - Y
    return (c * dx + s * dy, -s * dx + c * dy, thR - th)


def _leader_thR_dot(thR, e3, ref, p: ControllerParams):
    # eq. (21), Paper I
    return (ref[3] * math.sin(ref[2] - thR) - p.gains.k3 * e3) / p.robot.d


def leader_terms(z, inj, ref, p: ControllerParams) -> ControlTerms:
    """Leader control at one instant; ``inj`` = L (x_hat - y), the held output injection."""
    g, rp = p.gains, p.robot
    xh, thR = z[:5], z[5]
    X, Y, th, v, w = xh
    Xr, Yr, thr, vr, wr, vr_dot, _ = ref
    e1, e2, e3 = _leader_errors(xh, thR, ref)
    thR_dot = _leader_thR_dot(thR, e3, ref, p)
    # eq. (26)
    vc = vr * math.cos(thr - th) + g.k1 * e1
    wc = (vr * math.sin(thr - thR) + g.k2 * e2) / rp.d
    # observer pose rate, eq. (18)
    kx, ky, kth = kinematics(th, v, w, rp.d)
    Xd, Yd, thd = kx - inj[0], ky - inj[1], kth - inj[2]
    c, s = math.cos(th), math.sin(th)
    dxr, dyr = vr * math.cos(thr) - Xd, vr * math.sin(thr) - Yd
    e1d = thd * e2 + c * dxr + s * dyr
    e2d = -thd * e1 - s * dxr + c * dyr
    vc_dot = vr_dot * math.cos(thr - th) - vr * math.sin(thr - th) * (wr - thd) + g.k1 * e1d
    wc_dot = (vr_dot * math.sin(thr - thR) + vr * math.cos(thr - thR) * (wr - thR_dot) + g.k2 * e2d) / rp.d
    return _finish(e1, e2, e3, vc, wc, vc_dot, wc_dot, v, w, thR_dot, p)


# --- follower ----------------------------------------------------------------------------


def _follower_errors(xh, thR, ref, geo: FormationGeometry):
    L, psi, th = xh[0], xh[1], xh[2]
    thl = ref[0]
    c, s = math.cos(th), math.sin(th)
    dx = geo.L_d * math.cos(geo.psi_d + thl) - L * math.cos(psi + thl)
    dy = geo.L_d * math.sin(geo.psi_d + thl) - L * math.sin(psi + thl)
    return (c * dx + s * dy, -s * dx + c * dy, thR - th)


def follower_terms(z, inj, ref, p: ControllerParams) -> ControlTerms:
    """Follower control at one instant (eqs. 20, 22, 27, 31, 32)."""
    g, rp, geo = p.gains, p.robot, p.geometry
    d, Ld, psid = rp.d, geo.L_d, geo.psi_d
    xh, thR = z[:5], z[5]
    L, psi, th, v, w = xh
    thl, vl, wl, vl_dot, wl_dot = ref
    e1, e2, e3 = _follower_errors(xh, thR, ref, geo)
    thlj = thl - th
    ca, sa = math.cos(psid + thlj), math.sin(psid + thlj)
    # eq. (22); the same numerator, plus k3 e3, gives w_c of eq. (27)
    num = wl * Ld * ca + vl * math.sin(thl - thR) + g.k2 * e2
    thR_dot = num / d
    # eq. (27)
    vc = vl * math.cos(thlj) + g.k1 * e1 - wl * Ld * sa
    wc = (num + g.k3 * e3) / d
    # observer rate, eqs. (4), (18)
    kL, kpsi, kth = follower_kinematics(L, psi, th, v, w, thl, vl, wl, d)
    Ld_, psid_, thd = kL - inj[0], kpsi - inj[1], kth - inj[2]
    cpl, spl = math.cos(psi + thl), math.sin(psi + thl)
    cdl, sdl = math.cos(psid + thl), math.sin(psid + thl)
    dxd = -Ld * sdl * wl - Ld_ * cpl + L * spl * (psid_ + wl)
    dyd = Ld * cdl * wl - Ld_ * spl - L * cpl * (psid_ + wl)
    c, s = math.cos(th), math.sin(th)
    e1d = thd * e2 + c * dxd + s * dyd
    e2d = -thd * e1 - s * dxd + c * dyd
    e3d = thR_dot - thd
    thlj_d = wl - thd
    vc_dot = (vl_dot * math.cos(thlj) - vl * math.sin(thlj) * thlj_d + g.k1 * e1d
              - wl_dot * Ld * sa - wl * Ld * ca * thlj_d)
    wc_dot = (wl_dot * Ld * ca - wl * Ld * sa * thlj_d + vl_dot * math.sin(thl - thR)
              + vl * math.cos(thl - thR) * (wl - thR_dot) + g.k2 * e2d + g.k3 * e3d) / d
    return _finish(e1, e2, e3, vc, wc, vc_dot, wc_dot, v, w, thR_dot, p)


def _finish(e1, e2, e3, vc, wc, vc_dot, wc_dot, v, w, thR_dot, p: ControllerParams) -> ControlTerms:
    k4, rp = p.gains.k4, p.robot
    # eq. (32)
    uv, uw = vc_dot + k4 * (vc - v), wc_dot + k4 * (wc - w)
    # eq. (31): tau_hat = M u_hat + F(V_hat)
    fv, fw = friction(v, w, rp)
    tau = (rp.m * uv + fv, rp.I * uw + fw)
    return ControlTerms((e1, e2, e3), (vc, wc), (vc_dot, wc_dot), (uv, uw), tau, thR_dot)


TERMS = {LEADER: leader_terms, FOLLOWER: follower_terms}


def injection(z, y, gains: ControlGains):
    """Output injection L (x_hat - y) of eq. (18), L = diag(l1..l5)."""
    return (gains.l1 * (z[0] - y[0]), gains.l2 * (z[1] - y[1]), gains.l3 * (z[2] - y[2]),
            gains.l4 * (z[3] - y[3]), gains.l5 * (z[4] - y[4]))


def residual(z, y):
    """Residual x_tilde = x_hat - y, eq. (19) (Paper II eq. 9 under a sensor attack)."""
    return (z[0] - y[0], z[1] - y[1], z[2] - y[2], z[3] - y[3], z[4] - y[4])


def observer_derivative(z, role, tau, inj, ref, extra, p: ControllerParams):
    """dz/dt with tau_hat, injection, ref and the mitigation term ``extra`` held (eq. 18/45)."""
    rp = p.robot
    xh, thR = z[:5], z[5]
    _, _, th, v, w = xh
    if role == LEADER:
        kx, ky, kth = kinematics(th, v, w, rp.d)
        thR_dot = _leader_thR_dot(thR, thR - th, ref, p)
    else:
        kx, ky, kth = follower_kinematics(xh[0], xh[1], th, v, w, ref[0], ref[1], ref[2], rp.d)
        e2 = _follower_errors(xh, thR, ref, p.geometry)[1]
        thR_dot = (ref[2] * p.geometry.L_d * math.cos(p.geometry.psi_d + ref[0] - th)
                   + ref[1] * math.sin(ref[0] - thR) + p.gains.k2 * e2) / rp.d
    fv, fw = friction(v, w, rp)
    return (
        kx - inj[0],
        ky - inj[1],
        kth - inj[2],
        (tau[0] - fv) / rp.m - inj[3] + extra[0],
        (tau[1] - fw) / rp.I - inj[4] + extra[1],
        thR_dot,
    )


# --- FLNN mitigation ---------------------------------------------------------------------


class FLNN:
    """Functional-link NN w = W^T phi(x_bar) (eq. 38) with fixed random hidden weights."""

    def __init__(self, role: str, p: FLNNParams):
        rng = np.random.RandomState(p.seed)
        n_in = 15
        self.A = rng.normal(scale=p.input_weight_scale, size=(p.n_hidden, n_in))
        self.b = rng.normal(scale=p.input_weight_scale, size=p.n_hidden)
        ps = p.position_scale
        if role == LEADER:
            scale = [ps, ps, math.pi, 1, 1, ps, ps, math.pi, 1, 1]
        else:
            scale = [1, math.pi, math.pi, 1, 1, math.pi, 1, 1, 1, 1]
        self.scale = np.array(scale + [1.0] * 5)
        self.angles = [2, 7] if role == LEADER else [1, 2, 5]
        self.p = p

    def basis(self, y, ref, xt) -> np.ndarray:
        """phi(x_bar) = [1, sigmoid(A x_bar_n + b)], x_bar = [y, ref[:5], x_tilde]."""
        xb = np.array([*y, *ref[:5], *xt], dtype=float)
        for i in self.angles:
            xb[i] = wrap_angle(xb[i])
        a = self.A @ (xb / self.scale) + self.b
        return np.concatenate(([1.0], 1.0 / (1.0 + np.exp(-a))))

    def tau_mit(self, W: np.ndarray, phi: np.ndarray, ec, rp: RobotParams):
        """tau_mit = W^T phi - L_mit e_c, eq. (39), L_mit = M diag(l_mit)."""
        wp = W.T @ phi
        return (float(wp[0]) - rp.m * self.p.l_mit1 * ec[0], float(wp[1]) - rp.I * self.p.l_mit2 * ec[1])

    def weight_step(self, W: np.ndarray, phi: np.ndarray, err, h: float, rp: RobotParams) -> np.ndarray:
        """Exact solution over h of eq. (48)/(49) with phi and err = V_tilde + e_c held:
        dW/dt = -F phi err^T M^-1 - kappa F W."""
        F, kappa = self.p.F, self.p.kappa
        G = -F * np.outer(phi, (err[0] / rp.m, err[1] / rp.I))
        a = kappa * F
        if a == 0.0:
            return W + h * G
        decay = math.exp(-a * h)
        return decay * W + (1.0 - decay) / a * G


# --- the controller-observer as one stepping object -----------------------------------------


class ControllerObserver:
    """Controller-observer of one robot: state, outputs at t_k, and the step to t_k + h.

    This is what the controller FMU wraps; tests and reference runs use it directly.
    """

    def __init__(self, role: str, p: ControllerParams, z0, delay_y=None, delay_tau: int = 0):
        if role not in TERMS:
            raise ValueError(f"controller role: expected 'leader' or 'follower', got {role!r}")
        self.role, self.p = role, p
        self.z = tuple(float(v) for v in z0)
        self.nn = FLNN(role, p.flnn)
        self.W = np.zeros((p.flnn.n_basis, 2))
        self.alarm_time = -1.0
        self.mitigating = False
        # known delays (portable mode, see :meth:`evaluate`/:meth:`step`); None: none
        self.delay_y = tuple(int(m) for m in delay_y) if delay_y is not None and any(delay_y) else None
        self.delay_tau = int(delay_tau)
        if (self.delay_y and min(self.delay_y) < 0) or self.delay_tau < 0:
            raise ValueError(f"delays must be >= 0 steps, got {delay_y}, {delay_tau}")
        self.z_hist: list = []  # past z, most recent last
        self.tau_hist: list = []  # the tau_hat of past evaluations, most recent last
        self.n = 0  # steps taken

    # state save/restore (FMI get/set FMU state)
    def get_state(self) -> dict:
        return {"z": list(self.z), "W": self.W.tolist(), "alarm_time": self.alarm_time,
                "mitigating": self.mitigating, "z_hist": [list(z) for z in self.z_hist],
                "tau_hist": [list(t) for t in self.tau_hist], "n": self.n}

    def set_state(self, s: dict) -> None:
        self.z = tuple(s["z"])
        self.W = np.array(s["W"], dtype=float).reshape(self.W.shape)
        self.alarm_time = float(s["alarm_time"])
        self.mitigating = bool(s["mitigating"])
        self.z_hist = [tuple(z) for z in s["z_hist"]]
        self.tau_hist = [tuple(t) for t in s["tau_hist"]]
        self.n = int(s["n"])

    def start_delayed(self, first: dict) -> None:
        """Known actuation delay: the torque reaching the plant during the first
        ``delay_tau - 1`` steps is zero, then ``first`` (the evaluation made at
        initialisation, held as the first output), then each step's evaluation."""
        if self.delay_tau:
            self.tau_hist = [(0.0, 0.0)] * (self.delay_tau - 1) + [tuple(first["terms"].tau)]

    def _compared(self, y):
        """(z, y) the residual compares: with measurement delays ``delay_y`` (steps, per
        channel) each measured channel is compared with the estimate of the instant it was
        measured at, z of ``m`` steps ago; a channel whose first sample has not arrived yet
        (fewer than ``m`` steps taken) is not compared (zero residual)."""
        if self.delay_y is None:
            return self.z, y
        hist, n = self.z_hist, self.n
        zs = [self.z if m == 0 else hist[-m] if len(hist) >= m else (hist[0] if hist else self.z)
              for m in self.delay_y]
        zr = tuple(zs[i][i] for i in range(5)) + (self.z[5],)
        return zr, tuple(y[i] if n >= m else zr[i] for i, m in enumerate(self.delay_y))

    def _unwrapped(self, y):
        """A follower's measured bearing (y[1], wrapped to (-pi, pi] by the sensor) taken within
        pi of the observer's estimate: a follower behind its leader (psi near +-pi) crosses the
        wrap, and its bearing must not jump by 2 pi in the observer's output injection. Values
        within pi of the estimate are used as measured, bit for bit."""
        if self.role != FOLLOWER:
            return y
        gap = y[1] - self.z[1]
        if -math.pi <= gap <= math.pi:
            return y
        return (y[0], y[1] - 2.0 * math.pi * round(gap / (2.0 * math.pi)), *y[2:])

    def evaluate(self, y, ref) -> dict:
        """All outputs at the current instant from state and inputs (y, ref)."""
        p = self.p
        zr, y = self._compared(self._unwrapped(y))
        inj = injection(zr, y, p.gains)
        terms = TERMS[self.role](self.z, inj, ref, p)
        xt = residual(zr, y)
        v_hat = self.z[3:5]
        ec_hat = (terms.vc[0] - v_hat[0], terms.vc[1] - v_hat[1])  # eq. (23)
        ec = (terms.vc[0] - y[3], terms.vc[1] - y[4])  # eq. (28) = V_tilde + e_c_hat, eq. (40)
        tau_mit = (0.0, 0.0)
        phi = None
        if self.mitigating:
            phi = self.nn.basis(y, ref, xt)
            tau_mit = self.nn.tau_mit(self.W, phi, ec, p.robot)
        tau_cmd = (terms.tau[0] - tau_mit[0], terms.tau[1] - tau_mit[1])
        f_hat = friction(v_hat[0], v_hat[1], p.robot)
        acc_hat = ((terms.tau[0] - f_hat[0]) / p.robot.m - inj[3], (terms.tau[1] - f_hat[1]) / p.robot.I - inj[4])
        return {
            "terms": terms, "inj": inj, "residual": xt, "residual_norm": math.sqrt(sum(a * a for a in xt)),
            "ec_hat": ec_hat, "ec": ec, "tau_mit": tau_mit, "tau_cmd": tau_cmd, "phi": phi,
            "acc_hat": acc_hat,
        }

    def step(self, t: float, h: float, y, ref, out: dict | None = None) -> None:
        """Advance from t to t + h with the inputs (y, ref) sampled at t. With an actuation
        delay of ``delay_tau`` steps the observer's model is driven by the torque the plant
        receives now: that of the evaluation ``delay_tau`` steps ago."""
        p = self.p
        out = out if out is not None else self.evaluate(y, ref)
        # detector, Corollary 1: first crossing of the threshold after arming, latched
        if self.alarm_time < 0.0 and t >= p.detector.arm_time and out["residual_norm"] > p.detector.threshold:
            self.alarm_time = t
        extra = (0.0, 0.0)
        if self.mitigating:
            lm = p.flnn
            ec_hat = out["ec_hat"]
            extra = (lm.l_mit1 * ec_hat[0], lm.l_mit2 * ec_hat[1])  # B L_mit e_c_hat, eq. (45)
            xt = out["residual"]
            err = (xt[3] + out["ec"][0], xt[4] + out["ec"][1])  # V_tilde + e_c, eq. (48)
            self.W = self.nn.weight_step(self.W, out["phi"], err, h, p.robot)
        tau = out["terms"].tau
        if self.delay_tau:
            if len(self.tau_hist) < self.delay_tau:  # not started: zero torque before the first
                self.tau_hist[:0] = [(0.0, 0.0)] * (self.delay_tau - len(self.tau_hist))
            self.tau_hist.append(tuple(tau))
            tau = self.tau_hist.pop(0)
        if self.delay_y is not None:
            self.z_hist.append(self.z)
            del self.z_hist[:-max(self.delay_y)]
        self.n += 1
        self.z = rk4(observer_derivative, self.z, h, self.role, tau, out["inj"], ref, extra, p)
        if (p.flnn.enable and not self.mitigating and self.alarm_time >= 0.0
                and t + h >= self.alarm_time + p.flnn.delay - 1e-9):
            self.mitigating = True


def full_state_control(role: str, x, thR: float, ref, p: ControllerParams) -> ControlTerms:
    """The backstepping law with the true state (Lemmas 1, 2: eqs. 5-10, 14, 15), no observer.

    Equals :func:`leader_terms`/:func:`follower_terms` with a zero output injection.
    """
    return TERMS[role]((*x, thR), (0.0,) * 5, ref, p)


def true_tracking_error(role: str, x, thR: float, vc, ref, p: ControllerParams) -> tuple:
    """Tracking error (e1, e2, e3, e4, e5) of the true state: eq. (5) and eq. (28)."""
    if role == LEADER:
        e = _leader_errors(x, thR, ref)
    else:
        e = _follower_errors(x, thR, ref, p.geometry)
    return (*e, vc[0] - x[3], vc[1] - x[4])
