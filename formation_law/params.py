"""Parameters of the thesis's system, as frozen dataclasses.

Defaults are the thesis's values (Paper I section 5, Paper II section 5) as read in
``shared/spec/NOTES.md``. Every choice the text leaves open is a named field here, with the
NOTES reading as its default.

Units: SI throughout (m, s, kg, rad, N, N m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields


@dataclass(frozen=True)
class RobotParams:
    """Nonholonomic robot, Paper I eq. (1).

    ``d`` is the distance from the axle centre to the controlled point ahead of it (NOTES:
    the text's "diameter of the wheels" is wrong). ``R`` is the half axle (wheel to centre),
    ``r`` the wheel radius. Friction F(V) = [mu1 sgn(v) + mu2 v, mu3 sgn(w) + mu4 w] with
    sgn(x) = tanh(x / sign_eps) unless ``exact_sign`` (NOTES: the exact sign makes the covert
    case depend on round-off).
    """

    m: float = 5.0
    I: float = 3.0  # noqa: E741 - the thesis's symbol
    R: float = 0.175
    r: float = 0.08
    d: float = 0.4
    mu1: float = 0.2
    mu2: float = 0.2
    mu3: float = 0.2
    mu4: float = 0.2
    sign_eps: float = 1e-3
    exact_sign: bool = False


@dataclass(frozen=True)
class ControlGains:
    """Backstepping gains k1..k4 (Paper I eqs. 9, 10, 15) and observer gains l1..l5 (eq. 18)."""

    k1: float = 3.0
    k2: float = 2.0
    k3: float = 2.0
    k4: float = 2.0
    l1: float = 1.0
    l2: float = 1.0
    l3: float = 1.0
    l4: float = 3.0
    l5: float = 3.0


@dataclass(frozen=True)
class FormationGeometry:
    """Desired separation [m] and bearing [rad] of a follower to its leader (eq. 3)."""

    L_d: float = 2.0
    psi_d: float = math.radians(-120.0)


@dataclass(frozen=True)
class DetectorParams:
    """Residual threshold detector, Corollary 1 of Paper I ("a small constant delta").

    The detector is armed from ``arm_time`` on, so the initial-condition transient (the thesis
    attacks a converged formation) is not an alarm.
    """

    threshold: float = 0.01
    arm_time: float = 10.0


@dataclass(frozen=True)
class FLNNParams:
    """Functional-link NN mitigation, Paper I eqs. (38), (39), (45), (48), (49).

    phi(x_bar) = [1, sigmoid(A x_bar_n + b)] with fixed random input weights (seeded),
    x_bar_n = x_bar / input_scale elementwise; x_bar = [y, x_r, x_tilde] (the acceleration
    part of eq. (38)'s input is left out: it would make an algebraic loop, NOTES).
    L_mit = M diag(l_mit1, l_mit2) (NOTES: l_mit = 1).
    """

    enable: bool = False
    delay: float = 5.0
    F: float = 10.0
    kappa: float = 0.1
    l_mit1: float = 1.0
    l_mit2: float = 1.0
    n_hidden: int = 10
    seed: int = 1
    input_weight_scale: float = 1.0
    position_scale: float = 100.0

    @property
    def n_basis(self) -> int:
        return self.n_hidden + 1


@dataclass(frozen=True)
class AuxParams:
    """Auxiliary system of Paper II eqs. (15)-(28): an LSMD and a TSMD on the chassis.

    The reference oscillator (eq. 19) has the same mass/inertia and spring, zero damping.
    Lambda_aux, K_v,aux and L_aux are diagonal (NOTES: I, 2I, 2I).
    """

    m_lsmd: float = 0.2
    b_lsmd: float = 0.01
    k_lsmd: float = 0.2
    J_tsmd: float = 0.2
    b_tsmd: float = 0.01
    k_tsmd: float = 0.2
    lam: float = 1.0
    k_v: float = 2.0
    l_aux: float = 2.0
    ref_amp_lsmd: float = 0.1
    ref_amp_tsmd: float = 0.1
    threshold: float = 0.005
    arm_time: float = 10.0


@dataclass(frozen=True)
class CartProfile:
    """Reference cart velocity profile (eq. 2): piecewise constant v_r, w_r.

    ``w_segments`` is a tuple of (t_start, t_end, w) with w_r = w on t_start <= t <= t_end and
    0 elsewhere; the default is the thesis's (+0.15 on [10, 25], -0.15 on [40, 55]).
    """

    v_r: float = 0.8
    w_segments: tuple = ((10.0, 25.0, 0.15), (40.0, 55.0, -0.15))


@dataclass(frozen=True)
class AttackParams:
    """Attacker, Paper I eq. (17) (FDI) and Paper II eqs. (8)-(14) (covert).

    mode: 0 off, 1 FDI on the actuator channel, 2 covert (actuator attack plus sensors
    replaced by a virtual copy of the robot started from the true state at ``sensor_onset``).
    Actuator profile per channel c in (v, w):
    w_c(t) = offset_c + amp_c sin(freq_c t + phase_c) on onset <= t < onset + duration.
    """

    mode: int = 0
    onset: float = 90.0
    duration: float = math.inf
    offset_v: float = 0.0
    offset_w: float = 0.0
    amp_v: float = 0.0
    amp_w: float = 0.0
    freq_v: float = 0.0
    freq_w: float = 0.0
    phase_v: float = 0.0
    phase_w: float = 0.0
    sensor_onset: float = 90.0
    sensor_duration: float = math.inf


def field_names(cls) -> list[str]:
    """Names of a params dataclass's fields, in declaration order."""
    return [f.name for f in fields(cls)]


__all__ = [
    "RobotParams",
    "ControlGains",
    "FormationGeometry",
    "DetectorParams",
    "FLNNParams",
    "AuxParams",
    "CartProfile",
    "AttackParams",
    "field_names",
    "field",
]
