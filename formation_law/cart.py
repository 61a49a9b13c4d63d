"""Reference cart, Paper I eq. (2): a unicycle with a piecewise-constant velocity profile.

State (X_r, Y_r, theta_r) [m, m, rad]. Between switch times the unicycle has a closed-form
solution, so :func:`cart_step` is exact (it splits a step at the profile's switch times).
"""

from __future__ import annotations

import math

from .params import CartProfile


def cart_velocity(t: float, p: CartProfile) -> tuple[float, float]:
    """(v_r, w_r) at time t: w_r = w on t_start <= t <= t_end of a segment, else 0."""
    w = 0.0
    for t0, t1, ws in p.w_segments:
        if t0 <= t <= t1:
            w = ws
            break
    return (p.v_r, w)


def _switch_times(p: CartProfile):
    for t0, t1, _ in p.w_segments:
        yield t0
        yield t1


def _advance(state, v: float, w: float, dt: float):
    x, y, th = state
    if abs(w) < 1e-12:
        return (x + v * math.cos(th) * dt, y + v * math.sin(th) * dt, th)
    th1 = th + w * dt
    return (x + v / w * (math.sin(th1) - math.sin(th)), y - v / w * (math.cos(th1) - math.cos(th)), th1)


def cart_step(state, t: float, h: float, p: CartProfile):
    """Exact solution of eq. (2) from t to t + h."""
    cuts = sorted(s for s in _switch_times(p) if t < s < t + h)
    edges = [t, *cuts, t + h]
    for a, b in zip(edges[:-1], edges[1:]):
        v, w = cart_velocity(0.5 * (a + b), p)
        state = _advance(state, v, w, b - a)
    return state
