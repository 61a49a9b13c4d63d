"""Robot kinematics and dynamics, Paper I eqs. (1) and (4).

State of a robot in global coordinates: x = (X, Y, theta, v, w) with (X, Y) [m] the
controlled point at distance d ahead of the axle centre, theta [rad] the heading (not wrapped),
v [m/s] and w [rad/s] the linear and angular velocity. Torque input tau = (tau_v [N],
tau_w [N m]) is the transformed input of eq. (1).

Plain floats and tuples: these run in the co-simulation hot loop.
"""

from __future__ import annotations

import math

from .params import RobotParams


def sgn(x: float, p: RobotParams) -> float:
    """Sign used in the friction: tanh(x / sign_eps), or the exact sign (NOTES)."""
    if p.exact_sign:
        return (x > 0.0) - (x < 0.0)
    return math.tanh(x / p.sign_eps)


def friction(v: float, w: float, p: RobotParams) -> tuple[float, float]:
    """Surface friction F(V) = [mu1 sgn(v) + mu2 v, mu3 sgn(w) + mu4 w] (Paper I, section 5)."""
    if p.exact_sign:  # sgn inlined (the hot loop calls this several times per step)
        sv, sw = (v > 0.0) - (v < 0.0), (w > 0.0) - (w < 0.0)
    else:
        eps = p.sign_eps
        sv, sw = math.tanh(v / eps), math.tanh(w / eps)
    return (p.mu1 * sv + p.mu2 * v, p.mu3 * sw + p.mu4 * w)


def acceleration(v: float, w: float, tau_v: float, tau_w: float, p: RobotParams) -> tuple[float, float]:
    """dV/dt = M^-1 (tau - F(V)), eq. (1) with V_m = 0 (Remark 2)."""
    fv, fw = friction(v, w, p)
    return ((tau_v - fv) / p.m, (tau_w - fw) / p.I)


def kinematics(theta: float, v: float, w: float, d: float) -> tuple[float, float, float]:
    """d(X, Y, theta)/dt of the controlled point, eq. (1)."""
    c, s = math.cos(theta), math.sin(theta)
    return (v * c - d * w * s, v * s + d * w * c, w)


def plant_derivative(x, tau, p: RobotParams):
    """Right-hand side of eq. (1): x = (X, Y, theta, v, w), tau = (tau_v, tau_w)."""
    _, _, theta, v, w = x
    dx, dy, dth = kinematics(theta, v, w, p.d)
    dv, dw = acceleration(v, w, tau[0], tau[1], p)
    return (dx, dy, dth, dv, dw)


def rk4(f, x, h: float, *args):
    """One classical Runge-Kutta step of dx/dt = f(x, *args) over h (sequences of floats; the
    result a tuple). The intermediate states are lists: f indexes or unpacks its state."""
    hh, h6 = 0.5 * h, h / 6.0  # the factors of a + 0.5 h b and a + h / 6 (...), bit for bit
    k1 = f(x, *args)
    k2 = f([a + hh * b for a, b in zip(x, k1)], *args)
    k3 = f([a + hh * b for a, b in zip(x, k2)], *args)
    k4 = f([a + h * b for a, b in zip(x, k3)], *args)
    return tuple([a + h6 * (b + 2.0 * c + 2.0 * e + g) for a, b, c, e, g in zip(x, k1, k2, k3, k4)])


def wheeled_derivative(x, t_r: float, t_l: float, p: RobotParams, wheel_inertia: float = 0.0,
                       wheel_friction: float = 0.0):
    """dx/dt of the robot driven by its wheel torques [N m] (right, left), with each wheel's
    inertia J_w [kg m2] reflected into the body's mass (m + 2 J_w / r^2) and inertia
    (I + 2 J_w R^2 / r^2) and a viscous wheel friction b_w [N m s/rad]; eq. (1) when both are 0."""
    wr, wl = wheel_speeds(x[3], x[4], p)
    fv, fw = robot_force(t_r - wheel_friction * wr, t_l - wheel_friction * wl, p)
    m_eff = p.m + 2.0 * wheel_inertia / p.r ** 2
    i_eff = p.I + 2.0 * wheel_inertia * p.R ** 2 / p.r ** 2
    dv, dw = acceleration(x[3], x[4], fv, fw, p)
    dv, dw = dv * p.m / m_eff, dw * p.I / i_eff
    kx, ky, kth = kinematics(x[2], x[3], x[4], p.d)
    return (kx, ky, kth, dv, dw)


def plant_step(x, tau, h: float, p: RobotParams):
    """Advance the robot over h with the torque held (zero-order hold), RK4."""
    return rk4(plant_derivative, x, h, tau, p)


def axle_centre(x, p: RobotParams) -> tuple[float, float]:
    """Axle centre of a robot whose controlled point is (X, Y)."""
    return (x[0] - p.d * math.cos(x[2]), x[1] - p.d * math.sin(x[2]))


def wrap_angle(a: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))


def separation_bearing(leader_pose, follower_pose, p_leader: RobotParams) -> tuple[float, float]:
    """Separation L and bearing Psi of a follower to its leader (eq. 3, Figure 2).

    L is the distance from the leader's axle centre to the follower's controlled point, Psi its
    direction in the leader's frame, wrapped to (-pi, pi]. With this definition eq. (4) is
    exact (NOTES).
    """
    ax, ay = axle_centre(leader_pose, p_leader)
    dx, dy = follower_pose[0] - ax, follower_pose[1] - ay
    return (math.hypot(dx, dy), wrap_angle(math.atan2(dy, dx) - leader_pose[2]))


def follower_pose_at(leader_pose, L: float, psi: float, theta: float, p_leader: RobotParams):
    """Global (X, Y, theta) of a follower at separation L, bearing psi and heading theta."""
    ax, ay = axle_centre(leader_pose, p_leader)
    a = leader_pose[2] + psi
    return (ax + L * math.cos(a), ay + L * math.sin(a), theta)


def follower_kinematics(L, psi, theta, v, w, theta_l, v_l, w_l, d):
    """d(L, Psi, theta)/dt of a follower, eq. (4), gamma = Psi + theta_l - theta."""
    g = psi + theta_l - theta
    cg, sg = math.cos(g), math.sin(g)
    dL = v * cg - v_l * math.cos(psi) + d * w * sg
    dpsi = (v_l * math.sin(psi) - v * sg + d * w * cg) / L - w_l
    return (dL, dpsi, w)


def wheel_torques(tau_v: float, tau_w: float, p: RobotParams) -> tuple[float, float]:
    """Right and left wheel torques [N m] giving the robot force tau_v and torque tau_w.

    tau_v = (T_r + T_l) / r and tau_w = R (T_r - T_l) / r.
    """
    s = tau_v * p.r
    dlt = tau_w * p.r / p.R
    return (0.5 * (s + dlt), 0.5 * (s - dlt))


def robot_force(t_right: float, t_left: float, p: RobotParams) -> tuple[float, float]:
    """Inverse of :func:`wheel_torques`."""
    return ((t_right + t_left) / p.r, p.R * (t_right - t_left) / p.r)


def wheel_speeds(v: float, w: float, p: RobotParams) -> tuple[float, float]:
    """Right and left wheel angular velocities [rad/s] of a robot moving at (v, w)."""
    return ((v + p.R * w) / p.r, (v - p.R * w) / p.r)


def robot_velocity(wr: float, wl: float, p: RobotParams) -> tuple[float, float]:
    """Inverse of :func:`wheel_speeds`: (v, w) from wheel angular velocities [rad/s]."""
    return (p.r * (wr + wl) / 2.0, p.r * (wr - wl) / (2.0 * p.R))
