"""Per-robot figures of merit of a run (summary.json), computed from the recorded series.

True quantities (tracking error, estimation error) come from the plants' outputs, not from
what the robot's possibly falsified sensors report; the laws are those of
:mod:`formation_law.control`.
"""

from __future__ import annotations

import math

import numpy as np

from fmus.names import (
    ACC,
    ALARM,
    ALARM_TIME,
    ATTACK_SIGNALS,
    ATTACKER,
    AUX,
    CART,
    CTRL,
    LEADER_POSE,
    MITIGATION,
    NN_NORM,
    PLANT,
    POSE,
    RESIDUAL_NORM,
    SEP,
    STATE,
    TORQUE,
    VEL,
    component,
    robot_of,
)
from formation_law.control import FOLLOWER, LEADER, ControllerParams, true_tracking_error
from formation_law.robot import wrap_angle


def default_record(system) -> list:
    """Variables recorded by default: what the summary, figures and report need."""
    rec = [(CART, v) for v in STATE]
    for r in robots_of(system):
        rec += [(component(r, PLANT), v) for v in (*STATE, *SEP, *ACC)]
        rec += [(component(r, CTRL), v) for v in (*(f"x_hat[{i}]" for i in range(1, 6)), "theta_R_hat", "vc.v",
                                                   "vc.w", *TORQUE, RESIDUAL_NORM, ALARM, ALARM_TIME, MITIGATION,
                                                   NN_NORM, "track.e_norm")]
        rec += [(component(r, AUX), v) for v in (RESIDUAL_NORM, ALARM, ALARM_TIME)]
        rec += [(component(r, ATTACKER), v) for v in ATTACK_SIGNALS]
    return [(c, v) for c, v in rec if c in system.components]


def residual_record(system) -> list:
    """The residual vectors of every robot (``[run] record = "detectors"``: campaigns score them)."""
    rec = []
    for r in robots_of(system):
        rec += [(component(r, CTRL), f"residual[{i}]") for i in range(1, 6)]
        rec += [(component(r, AUX), f"residual[{i}]") for i in range(1, 5)]
    return [(c, v) for c, v in rec if c in system.components]


def is_formation(system) -> bool:
    """A formation of this project's FMUs: the cart and, per robot, plant, controller, aux
    detector and attacker (what the formation summary and figures read)."""
    robots = robots_of(system)
    return CART in system.components and bool(robots) and all(
        component(r, role) in system.components for r in robots for role in (PLANT, CTRL, AUX, ATTACKER))


def generic_summary(res, system, scenario) -> dict:
    """summary.json of any system: per recorded output its unit, final, minimum and maximum
    (text outputs: the final value)."""
    t = res.time
    out = {"scenario": scenario.name, "title": scenario.title, "kind": "system",
           "status": "ok" if res.error is None else "error",
           "error": None if res.error is None else str(res.error),
           "simulated_until": float(t[-1]) if len(t) else None, "wall_time_s": round(res.wall_time, 3),
           "steps": res.steps, "ended_by": res.stats.get("ended_by"), "outputs": {}}
    types = res.types or ["Real"] * len(res.columns)
    for j, name in enumerate(res.columns[1:], start=1):
        info = {"type": types[j], "unit": (res.units[j] if res.units else "") or None}
        col = res.data[:, j]
        if types[j] == "String":
            info["final"] = str(col[-1]) if len(col) else None
        elif len(col):
            col = col.astype(float)
            info.update(final=_num(col[-1], types[j]), min=_num(col.min(), types[j]), max=_num(col.max(), types[j]))
        out["outputs"][name] = info
    return out


def _num(x, vtype):
    x = float(x)
    return bool(x) if vtype == "Boolean" else int(x) if vtype in ("Integer", "Enumeration") else x


def robots_of(system) -> list:
    robots = system.annotations.get("robots")
    if robots:
        return list(robots)
    return [robot_of(n) for n in system.components if robot_of(n)]


def leader_of(system, robot) -> str | None:
    """The robot whose plant drives this robot's plant's leader_pose (None for the leader)."""
    for c in system.connections:
        if c.dst == (component(robot, PLANT), LEADER_POSE[0]):
            return robot_of(c.src[0])
    return None


def _col(res, name):
    try:
        return res.column(name)
    except KeyError:
        return None


def robot_series(res, system, robot) -> dict:
    """True and estimated series of one robot, aligned with res.time."""
    return series_of(res, robot, leader_of(system, robot))


def series_of(res, robot, leader) -> dict:
    """:func:`robot_series` of a robot whose leader is known (None: it leads); ``res`` needs
    only ``time`` and ``column(name)``."""
    role = LEADER if leader is None else FOLLOWER
    p = f"{component(robot, PLANT)}."
    c = f"{component(robot, CTRL)}."
    n = len(res.time)
    if role == LEADER:
        truth = [res.column(p + v) for v in STATE]
        ref = [res.column(f"{CART}.{v}") for v in STATE]
        ref += [np.zeros(n), np.zeros(n)]
    else:
        truth = [res.column(p + v) for v in (*SEP, POSE[2], *VEL)]
        lp = f"{component(leader, PLANT)}."
        ref = [res.column(lp + v) for v in (POSE[2], *VEL, *ACC)]
    xhat = [res.column(f"{c}x_hat[{i}]") for i in range(1, 6)]
    thR, vcv, vcw = res.column(c + "theta_R_hat"), res.column(c + "vc.v"), res.column(c + "vc.w")
    cp = ControllerParams()
    track = np.empty(n)
    est = np.empty(n)
    channels = np.empty((n, 5))
    ang = (1, 2) if role == FOLLOWER else (2,)
    with np.errstate(over="ignore", invalid="ignore"):  # a diverged run: inf/nan, reported as such
        for k in range(n):
            x = tuple(a[k] for a in truth)
            e = true_tracking_error(role, x, thR[k], (vcv[k], vcw[k]), tuple(a[k] for a in ref), cp)
            track[k] = math.sqrt(sum(v * v for v in e))
            d = [xhat[i][k] - x[i] for i in range(5)]
            for i in ang:
                d[i] = wrap_angle(d[i])
            channels[k] = d
            est[k] = math.sqrt(sum(v * v for v in d))
    return {"role": role, "leader": leader, "true_tracking_error": track, "true_estimation_error": est,
            "estimation_error_channels": channels}  # x_hat - x per channel: x, y | L, psi, then theta, v, w


def _peak(t, y, t0=None, t1=None):
    if y is None or len(y) == 0:
        return None
    m = np.ones(len(t), bool)
    if t0 is not None:
        m &= t >= t0
    if t1 is not None:
        m &= t < t1
    return float(np.max(y[m])) if m.any() else None


def _first(t, cond):
    idx = np.flatnonzero(cond)
    return float(t[idx[0]]) if len(idx) else None


def summarize(res, system, scenario) -> dict:
    """summary.json content (keys documented in docs/reference/outputs.md)."""
    t = res.time
    onset = scenario.onset
    arm = scenario.detector.arm_time
    aux_arm = scenario.aux_detector.arm_time
    attacks = {a.robot: a for a in scenario.attacks}
    out = {"scenario": scenario.name, "title": scenario.title, "onset": onset,
           "status": "ok" if res.error is None else "error",
           "error": None if res.error is None else str(res.error),
           "simulated_until": float(t[-1]) if len(t) else None,
           "wall_time_s": round(res.wall_time, 3), "steps": res.steps,
           "detector": {"threshold": scenario.detector.threshold, "arm_time": arm},
           "aux_detector": {"threshold": scenario.aux_detector.threshold, "arm_time": aux_arm},
           "mitigation_delay": scenario.mitigation.delay if scenario.mitigation.enable else None, "robots": {}}
    cart_th = _col(res, "cart.pose.theta")
    for r in robots_of(system):
        s = robot_series(res, system, r)
        resid = res.column(f"{component(r, CTRL)}.residual.norm")
        aux = res.column(f"{component(r, AUX)}.residual.norm")
        alarm = res.column(f"{component(r, CTRL)}.alarm_time")[-1]
        aux_alarm = res.column(f"{component(r, AUX)}.alarm_time")[-1]
        a = attacks.get(r)
        a_on = a.onset if a else None
        last20 = t >= t[-1] - 20.0
        after = (t >= a_on) if a_on is not None else np.zeros(len(t), bool)
        theta = res.column(f"{component(r, PLANT)}.pose.theta")
        info = {
            "role": s["role"],
            "leader": s["leader"],
            "attacked": a is not None,
            "attack_type": a.type if a else None,
            "attack_onset": a_on,
            "residual_peak_before_onset": _peak(t, resid, arm, onset),
            "residual_peak_after_onset": _peak(t, resid, onset) if onset is not None else None,
            "residual_first_above_0.1": _first(t, (resid > 0.1) & (t >= arm)),
            "alarm_time": float(alarm) if alarm >= 0 else None,
            "aux_alarm_time": float(aux_alarm) if aux_alarm >= 0 else None,
            "detection_delay": float(alarm) - a_on if a is not None and alarm >= a_on else None,
            "aux_detection_delay": float(aux_alarm) - a_on if a is not None and aux_alarm >= a_on else None,
            "aux_residual_peak": _peak(t, aux, aux_arm),
            "mean_tracking_error_last_20s": float(np.mean(s["true_tracking_error"][last20])),
            "true_estimation_error_peak_after_onset": _peak(t, s["true_estimation_error"], a_on) if a_on else None,
            "true_estimation_error_above_1m_at": _first(t, after & (s["true_estimation_error"] > 1.0)),
            "heading_offset_end_deg": (math.degrees(wrap_angle(theta[-1] - cart_th[-1]))
                                       if cart_th is not None and len(t) else None),
            "nn_weight_norm_end": float(res.column(f"{component(r, CTRL)}.nn.w_norm")[-1]),
            "mitigation_active_end": bool(res.column(f"{component(r, CTRL)}.mitigation.active")[-1]),
        }
        out["robots"][r] = info  # full precision (a floor of 4e-12 is not 0)
    out["closest_approach"] = closest_approach(res, robots_of(system))
    return out


def closest_approach(res, robots, budget: float = 5e7) -> dict | None:
    """The least distance between two robots' controlled points over the recorded rows:
    {"distance" [m], "robots", "t" [s], "every_row"} (None for fewer than two robots). With
    more pairs x rows than ``budget``, every k-th row is taken (``every_row``: k)."""
    cols = [(res.column(f"{component(r, PLANT)}.pose.x"), res.column(f"{component(r, PLANT)}.pose.y"))
            for r in robots]
    if len(cols) < 2 or any(x is None or y is None for x, y in cols):
        return None
    xy = np.stack([np.stack(c, axis=1) for c in cols], axis=1)  # rows, robots, 2
    n = len(robots)
    k = max(1, int(math.ceil(len(xy) * n * (n - 1) / 2 / budget)))
    sub, t = xy[::k], res.time[::k]
    iu, ju = np.triu_indices(n, 1)
    best = (math.inf, 0, 0)  # distance, row, pair: rows in blocks of about 2e6 distances (memory)
    block = max(1, int(2e6 // max(len(iu), 1)))
    for r0 in range(0, len(sub), block):
        d = np.linalg.norm(sub[r0:r0 + block, iu] - sub[r0:r0 + block, ju], axis=2)  # rows, pairs
        d = np.where(np.isfinite(d), d, np.inf)
        row, pair = np.unravel_index(int(np.argmin(d)), d.shape)
        if d[row, pair] < best[0]:
            best = (float(d[row, pair]), r0 + row, pair)
    dist, row, pair = best
    return {"distance": dist, "robots": [robots[iu[pair]], robots[ju[pair]]], "t": float(t[row]), "every_row": k}
