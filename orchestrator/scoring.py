"""Detectors scored on one run's per-step residuals, and thresholds swept over many runs.

For each robot and residual (``obs``: the observer's x_hat - y, 5 components; ``aux``: the
auxiliary Z_hat - Z, 4 components) the three statistics of :mod:`formation_law.detectors` are
computed, calibrated on [arm, arm + calibration) of that run (attack-free by construction:
campaign onsets come later). From arm + calibration on the robot is monitored: before the
run's attack onset (the whole run when it has none) every alarm is false; a robot under attack
is detected when its statistic crosses the threshold within ``delay_bound`` of the onset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_law import detectors as det

from .core import checks

KINDS = {"obs": ("ctrl", 5), "aux": ("aux", 4)}


@dataclass(frozen=True)
class ScoreConfig:
    """``[score]`` of a campaign file."""

    window: int = checks.opt(20, checks.whole(1, 100_000))  # [steps] chi-square window
    drift: float = checks.opt(2.0, checks.real(0.0, 1e9))  # CUSUM slack per step beyond the mean n
    calibration: float = checks.opt(2.0, checks.real(0.0, 1e9, lo_open=True))  # [s] after arming
    delay_bound: float = checks.opt(2.0, checks.real(0.0, 1e9, lo_open=True))  # [s] a detection counts
    chi2_alpha: float = checks.opt(1e-4, checks.real(0.0, 0.5, lo_open=True))  # per-step, the row's threshold
    cusum_threshold: float = checks.opt(200.0, checks.real(0.0, 1e12, lo_open=True))


def residuals(res, robot: str, kind: str):
    """(steps x n) residual of ``robot`` from a result recorded with ``record = "detectors"``."""
    comp, n = KINDS[kind]
    idx = {c: j for j, c in enumerate(res.columns)}
    return res.data[:, [idx[f"{robot}.{comp}.residual[{i}]"] for i in range(1, n + 1)]].astype(float)


def statistics(t, r, arm: float, cfg: ScoreConfig) -> dict:
    calib = (t >= arm) & (t < arm + cfg.calibration)
    if calib.sum() < 2:
        raise ValueError(f"no calibration samples in [{arm}, {arm + cfg.calibration}) s")
    return det.statistics(r, calib, cfg.window, cfg.drift)


def thresholds(n: int, norm_threshold: float, cfg: ScoreConfig) -> dict:
    return {"norm": norm_threshold, "chi2": det.chi2_quantile(n * cfg.window, 1.0 - cfg.chi2_alpha),
            "cusum": cfg.cusum_threshold}


def score(t, stats: dict, thr: dict, mon_from: float, clean_until: float, onset, cfg: ScoreConfig) -> dict:
    """Per detector: false alarms in [mon_from, clean_until), detection delay after ``onset``
    (None: not attacked), detected within the bound."""
    out = {}
    seg = (t >= mon_from) & (t < clean_until)
    for d in det.DETECTORS:
        s = stats[d]
        out[f"{d}_threshold"] = float(thr[d])
        out[f"{d}_false_alarms"] = int(det.upcrossings(s[seg], [thr[d]])[0]) if seg.any() else 0
        if onset is None:
            out[f"{d}_delay"], out[f"{d}_detected"] = None, None
        else:
            tc = det.first_crossing(t, s, thr[d], onset)
            out[f"{d}_delay"] = None if tc is None else tc - onset
            out[f"{d}_detected"] = tc is not None and tc - onset <= cfg.delay_bound
    return out


def window(t, arm: float, onset, cfg: ScoreConfig):
    """(mon_from, clean_until, monitored seconds) of one robot of a run."""
    mon_from = arm + cfg.calibration
    clean_until = onset if onset is not None else float(t[-1]) + 1e-9
    return mon_from, clean_until, max(0.0, min(clean_until, float(t[-1])) - mon_from)


def sweep(entries, grid) -> dict:
    """Thresholds ``grid`` swept over ``entries`` (t, s, mon_from, clean_until, onset or None
    for an attack-free robot-run, delay bound): false alarms per hour of attack-free time, the
    fraction of attack-free robot-runs with a false alarm, the fraction of attacked ones detected
    within the bound, and the detection delays (NaN: not detected)."""
    grid = np.asarray(grid, dtype=float)
    fa, runs_fa, hours, n_clean = np.zeros(len(grid)), np.zeros(len(grid)), 0.0, 0
    detected, delays = [], []
    for t, s, mon_from, clean_until, onset, bound in entries:
        seg = (t >= mon_from) & (t < clean_until)
        if seg.any():
            c = det.upcrossings(s[seg], grid)
            fa += c
            runs_fa += c > 0
            hours += (min(clean_until, t[-1]) - mon_from) / 3600.0
            n_clean += 1
        if onset is not None:
            after = t >= onset
            ta, sa = t[after], s[after]
            cm = np.maximum.accumulate(sa) if len(sa) else sa
            k = np.searchsorted(cm, grid, side="right")  # first index with cummax > threshold
            d = np.where(k < len(sa), ta[np.minimum(k, len(sa) - 1)] - onset, np.nan)
            delays.append(d)
            detected.append(d <= bound)
    delays = np.array(delays) if delays else np.zeros((0, len(grid)))
    detected = np.array(detected) if detected else np.zeros((0, len(grid)), dtype=bool)
    return {"grid": grid, "fa_per_hour": fa / hours if hours else np.full(len(grid), np.nan),
            "fpr": runs_fa / n_clean if n_clean else np.full(len(grid), np.nan),
            "tpr": detected.mean(axis=0) if len(detected) else np.full(len(grid), np.nan),
            "delays": delays, "hours": hours, "clean_runs": n_clean, "attacked_runs": len(detected)}


def auc(fpr, tpr) -> float:
    """Area under (FPR, TPR), the curve closed at (0, 0) and (1, 1)."""
    x = np.concatenate(([0.0], np.asarray(fpr, dtype=float), [1.0]))
    y = np.concatenate(([0.0], np.asarray(tpr, dtype=float), [1.0]))
    o = np.lexsort((y, x))
    x, y = x[o], y[o]
    return float(np.sum((x[1:] - x[:-1]) * (y[1:] + y[:-1]) / 2.0))


def operating_point(curve, max_fa_per_hour: float = 1.0) -> dict:
    """The lowest threshold from which on every threshold has at most ``max_fa_per_hour`` false
    alarms per hour: its TPR and the median delay of its detections."""
    fa = np.nan_to_num(curve["fa_per_hour"], nan=np.inf)
    worst_above = np.maximum.accumulate(fa[::-1])[::-1]  # (a higher threshold can cross more often)
    ok = np.nonzero(worst_above <= max_fa_per_hour)[0]
    if not len(ok):
        return {"threshold": None, "tpr": None, "median_delay": None, "fa_per_hour": None}
    i = int(ok[0])
    d = curve["delays"][:, i] if len(curve["delays"]) else np.zeros(0)
    hit = d[np.isfinite(d)]
    return {"threshold": float(curve["grid"][i]), "tpr": float(curve["tpr"][i]),
            "median_delay": float(np.median(hit)) if len(hit) else None,
            "fa_per_hour": float(curve["fa_per_hour"][i])}


def grid_for(values, n: int = 300):
    """Thresholds spanning the statistics seen: log-spaced between the smallest positive value
    and just above the largest."""
    v = np.concatenate([np.asarray(x, dtype=float).ravel() for x in values]) if values else np.zeros(1)
    v = v[np.isfinite(v) & (v > 0)]
    if not len(v):
        return np.array([0.0])
    lo, hi = max(float(v.min()), 1e-300), float(v.max()) * 1.0001
    return np.concatenate(([0.0], np.geomspace(lo, hi, n))) if hi > lo else np.array([0.0, hi])


__all__ = ["ScoreConfig", "residuals", "statistics", "thresholds", "score", "window", "sweep", "auc",
           "operating_point", "grid_for"]
