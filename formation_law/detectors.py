"""Residual detectors scored on per-step residual series (arrays: steps x components).

- norm: ||r_k||, the thesis's detector (Paper I Corollary 1; Paper II for the aux residual);
- chi-square: g_k = sum over the last ``window`` steps of q_j = (r_j - mu)' S^-1 (r_j - mu),
  mu and S the residual's mean and covariance over an attack-free calibration interval; for
  white Gaussian residuals g is chi-square with n * window degrees of freedom;
- CUSUM: S_k = max(0, S_(k-1) + q_k - n - drift) (Page's one-sided CUSUM on q, whose mean is n
  without an attack), ``drift`` the slack per step.

Each gives a statistic series; a threshold turns it into alarms, so thresholds are swept on
stored statistics without rerunning anything (:func:`first_crossing`, :func:`upcrossings`).
"""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np

DETECTORS = ("norm", "chi2", "cusum")


def calibrate(r, floor: float = 1e-24):
    """(mean, covariance) of residual samples ``r`` (steps x n); the covariance floored at
    ``floor`` times the identity plus 1e-9 of its largest variance (a noise-free residual is
    round-off, its covariance near singular)."""
    r = np.asarray(r, dtype=float)
    if r.ndim != 2 or len(r) < 2:
        raise ValueError(f"calibration needs at least 2 samples of a vector residual, got shape {r.shape}")
    mu = r.mean(axis=0)
    cov = np.atleast_2d(np.cov(r, rowvar=False))
    cov = cov + (floor + 1e-9 * float(np.max(np.diag(cov)))) * np.eye(r.shape[1])
    return mu, cov


def whitened(r, mu, cov):
    """q_k = (r_k - mu)' cov^-1 (r_k - mu) per step."""
    d = np.asarray(r, dtype=float) - mu
    return np.einsum("ij,ij->i", d @ np.linalg.inv(cov), d)


def norm_statistic(r):
    return np.sqrt(np.einsum("ij,ij->i", np.asarray(r, dtype=float), np.asarray(r, dtype=float)))


def chi2_statistic(q, window: int):
    """Moving sum of ``q`` over ``window`` steps (fewer at the start)."""
    c = np.concatenate(([0.0], np.cumsum(q)))
    k = np.arange(1, len(q) + 1)
    return c[k] - c[np.maximum(k - int(window), 0)]


def cusum_statistic(q, n: int, drift: float):
    out = np.empty(len(q))
    s, slack = 0.0, n + drift
    for i, x in enumerate(q):
        s = max(0.0, s + x - slack)
        out[i] = s
    return out


def chi2_quantile(dof: float, p: float) -> float:
    """The p-quantile of chi-square(dof), Wilson-Hilferty (relative error < 1e-3 for dof >= 10)."""
    z = NormalDist().inv_cdf(p)
    a = 2.0 / (9.0 * dof)
    return dof * (1.0 - a + z * math.sqrt(a)) ** 3


def first_crossing(t, s, threshold: float, t_from: float, t_to: float = math.inf):
    """First time in [t_from, t_to) with s > threshold, else None."""
    m = (t >= t_from) & (t < t_to) & (s > threshold)
    i = int(np.argmax(m))
    return float(t[i]) if m[i] else None


def upcrossings(s, thresholds):
    """Alarms per threshold when an alarm clears once s falls back to the threshold or below:
    the number of k with s_(k-1) <= thr < s_k (and s_0 > thr counts once)."""
    s = np.asarray(s, dtype=float)
    thr = np.asarray(thresholds, dtype=float)
    lo = np.concatenate(([-np.inf], s[:-1]))
    up = s > lo
    lo, hi = np.sort(lo[up]), np.sort(s[up])
    # count of k with lo_k <= thr minus those with hi_k <= thr: lo_k <= thr < hi_k
    return np.searchsorted(lo, thr, side="right") - np.searchsorted(hi, thr, side="right")


def statistics(r, calib_mask, window: int, drift: float):
    """The three statistics of residual ``r`` calibrated on the steps ``calib_mask``."""
    mu, cov = calibrate(np.asarray(r)[calib_mask])
    q = whitened(r, mu, cov)
    n = np.asarray(r).shape[1]
    return {"norm": norm_statistic(r), "chi2": chi2_statistic(q, window), "cusum": cusum_statistic(q, n, drift)}
