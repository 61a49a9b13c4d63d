"""Residual detectors on per-step residual series (arrays: steps x components), and the
statistics that set their thresholds for a stated false-alarm rate.

The residuals of the formation are coloured (the aux residual's lag-1 autocorrelation is
about 0.995) and carry a deterministic part that follows the formation's motion. A test that
assumes white residuals is off by orders of magnitude, so the detectors here run on
*innovations*:

1. ``d_k = r_k - m_k``: the residual minus the mean trajectory ``m`` of attack-free
   calibration runs of the same scenario (same motion, other noise seeds), which removes the
   motion-driven part (:func:`deviations`).
2. ``e_k = d_k - c - sum_i A_i d_(k-i)``: the one-step prediction error of a vector
   autoregression VAR(p) fitted by least squares on the calibration deviations, its order
   chosen by BIC (:func:`fit_whitener`); ``q_k = e_k' S^-1 e_k`` with ``S`` the innovations'
   covariance is then close to iid chi-square(n) (:meth:`Whitener.q`).
3. chi-square: ``g_k`` the sum of ``q`` over the last ``window`` steps; CUSUM:
   ``S_k = max(0, S_(k-1) + q_k - n - drift)`` (Page's one-sided CUSUM).

A false alarm is an upcrossing of the threshold (:func:`upcrossings`); the thresholds for a
false-alarm rate are in :mod:`formation_law.thresholds`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

STATISTICS = ("norm", "chi2", "cusum")


def calibrate(r, floor: float = 1e-24):
    """(mean, covariance) of samples ``r`` (steps x n); the covariance floored at ``floor``
    times the identity plus 1e-9 of its largest variance (a noise-free residual is round-off,
    its covariance near singular)."""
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


def _lagged(d, p: int, start: int):
    """Regressors [1, d_(k-1), ..., d_(k-p)] and targets d_k for k >= start (start >= p)."""
    rows = len(d) - start
    x = np.empty((rows, 1 + p * d.shape[1]))
    x[:, 0] = 1.0
    for i in range(1, p + 1):
        x[:, 1 + (i - 1) * d.shape[1]:1 + i * d.shape[1]] = d[start - i:len(d) - i]
    return x, d[start:]


@dataclass(frozen=True)
class Whitener:
    """A VAR(p) prediction-error filter: ``d_k ~ c + sum_i A_i d_(k-i) + e_k``, e ~ (0, cov)."""

    order: int
    intercept: np.ndarray  # (n,)
    coef: np.ndarray  # (n, p n): [A_1 ... A_p]
    cov: np.ndarray  # (n, n) innovations' covariance (floored as in :func:`calibrate`)
    bic: tuple  # BIC per order 0..max_order

    def innovations(self, d):
        """e_k for k >= p; the first p rows are zero (no prediction yet)."""
        d = np.asarray(d, dtype=float)
        e = np.zeros_like(d)
        if len(d) > self.order:
            x, y = _lagged(d, self.order, self.order)
            e[self.order:] = y - x @ np.concatenate((self.intercept[:, None], self.coef), axis=1).T
        return e

    @property
    def basis(self):
        """Rows: the innovation directions that carry variance (eigenvalue above 1e-6 of the
        largest), each scaled by 1/sqrt(eigenvalue). A residual whose components are exact
        integrals of others (the aux system's positions of its velocities) has fewer."""
        lam, vec = np.linalg.eigh(self.cov)
        keep = lam > 1e-6 * lam[-1]
        return (vec[:, keep] / np.sqrt(lam[keep])).T

    @property
    def rank(self) -> int:
        return int(self.basis.shape[0])

    def q(self, d):
        """|B e_k|^2 per step, B the :attr:`basis` (chi-square(rank) for Gaussian e; zero for
        the first p steps)."""
        z = self.innovations(d) @ self.basis.T
        return np.einsum("ij,ij->i", z, z)


def _moving_mean(m, half_width: int):
    c = np.concatenate(([0.0], np.cumsum(m)))
    i = np.arange(len(m))
    lo, hi = np.maximum(i - half_width, 0), np.minimum(i + half_width + 1, len(m))
    return (c[hi] - c[lo]) / (hi - lo)


def _moving_max(m, half_width: int):
    from numpy.lib.stride_tricks import sliding_window_view

    pad = np.concatenate((np.full(half_width, -np.inf), m, np.full(half_width, -np.inf)))
    return sliding_window_view(pad, 2 * half_width + 1).max(axis=1)


def time_scale(q_runs, rank: int, half_width: int, spike_width: int = 5, spike_ratio: float = 3.0):
    """The calibration runs' mean of q at each step over the runs and +-``half_width`` steps,
    divided by ``rank``: q / scale is about unit-mean where the noise's effect on the residual
    follows the formation's motion. Where a velocity of the robot crosses zero, the sign of its
    friction term chatters with the noise: rare large q at a fixed time of the scenario, which
    a mean over a few runs does not see. There the scale is the runs' largest q within
    +-``spike_width`` steps over the chi-square(rank) quantile that N = runs (2 spike_width + 1)
    samples reach (1/N), where that is ``spike_ratio`` times the mean's. Runs cut to the shortest."""
    from scipy import stats

    k = min(len(x) for x in q_runs)
    runs = np.array([np.asarray(x, dtype=float)[:k] for x in q_runs])
    wide = _moving_mean(runs.mean(axis=0), half_width) / max(rank, 1)
    n = len(runs) * (2 * spike_width + 1)
    peak = _moving_max(runs.max(axis=0), spike_width) / stats.chi2.isf(1.0 / n, max(rank, 1))
    return np.maximum(np.where(peak > spike_ratio * wide, peak, wide), 1e-12)


def scaled_out_of_sample(q_runs, rank: int, half_width: int, clip: float):
    """Each calibration run's q divided by the scale of the *other* runs and clipped: what a new
    run's q looks like to the detectors (a run's own large values would inflate its own scale
    and hide its tail). Needs 2 runs or more; with one, its own scale."""
    if len(q_runs) < 2:
        return [np.minimum(q / time_scale(q_runs, rank, half_width)[:len(q)], clip) for q in q_runs]
    return [np.minimum(q / time_scale(q_runs[:j] + q_runs[j + 1:], rank, half_width)[:len(q)], clip)
            for j, q in enumerate(q_runs)]


def fit_whitener(segments, max_order: int = 8) -> Whitener:
    """VAR(p) fitted by least squares on every segment (steps x n, pooled, each segment's first
    ``max_order`` steps only as lags), p in 0..max_order minimizing BIC =
    log det S_p + log(N) (p n^2 + n) / N on the same N samples for every p."""
    segs = [np.asarray(s, dtype=float) for s in segments if len(s) > max_order + 1]
    if not segs:
        raise ValueError(f"whitening needs a segment of more than {max_order + 1} steps")
    n = segs[0].shape[1]
    best, bics = None, []
    for p in range(max_order + 1):
        parts = [_lagged(s, p, max_order) for s in segs]
        x, y = np.concatenate([a for a, _ in parts]), np.concatenate([b for _, b in parts])
        beta, *_ = np.linalg.lstsq(x, y, rcond=None)
        _, cov = calibrate(y - x @ beta)
        big = len(y)
        bic = float(np.linalg.slogdet(cov)[1] + math.log(big) * (p * n * n + n) / big)
        bics.append(bic)
        if best is None or bic < best[0]:
            best = (bic, p, beta, cov)
    _, p, beta, cov = best
    return Whitener(order=p, intercept=beta[0].copy(), coef=beta[1:].T.copy(), cov=cov, bic=tuple(bics))


def deviations(r, mean_trajectory):
    """``r`` minus the calibration runs' mean trajectory over r's steps (both from arming on)."""
    r = np.asarray(r, dtype=float)
    if len(mean_trajectory) < len(r):
        raise ValueError(f"the calibration runs cover {len(mean_trajectory)} steps, the run {len(r)}")
    return r - mean_trajectory[:len(r)]


def leave_one_out(runs):
    """Each calibration run's deviation from the mean of the *other* runs, scaled by
    sqrt(1 - 1/K^2) to the spread a new run shows against the mean of all K (variance
    (K+1)/K against K/(K-1) of the run's own), and the mean of all; runs cut to the shortest."""
    k = min(len(x) for x in runs)
    stack = np.stack([np.asarray(x, dtype=float)[:k] for x in runs])
    total = stack.sum(axis=0)
    mean = total / len(stack)
    if len(stack) == 1:
        return [stack[0] - mean], mean
    k = len(stack)
    scale = math.sqrt(1.0 - 1.0 / k ** 2)
    return [(x - (total - x) / (k - 1)) * scale for x in stack], mean


def norm_statistic(r):
    return np.sqrt(np.einsum("ij,ij->i", np.asarray(r, dtype=float), np.asarray(r, dtype=float)))


def chi2_statistic(q, window: int):
    """Moving sum of ``q`` over ``window`` steps (fewer at the start)."""
    c = np.concatenate(([0.0], np.cumsum(q)))
    k = np.arange(1, len(q) + 1)
    return c[k] - c[np.maximum(k - int(window), 0)]


def cusum_statistic(q, n: int, drift: float, start: float = 0.0):
    """Page's CUSUM of ``q - n - drift`` from ``start``, by Lindley's formula
    S_k = C_k - min(-start, min_(j<=k) C_j), C the cumulative sum."""
    c = np.cumsum(np.asarray(q, dtype=float) - (n + drift))
    return c - np.minimum(np.minimum.accumulate(c), -start) if len(c) else c


def chi2_quantile(dof: float, p: float) -> float:
    """The p-quantile of chi-square(dof), Wilson-Hilferty (relative error < 1e-3 for dof >= 10)."""
    z = NormalDist().inv_cdf(p)
    a = 2.0 / (9.0 * dof)
    return dof * (1.0 - a + z * math.sqrt(a)) ** 3


def first_crossing(t, s, threshold: float, t_from: float, t_to: float = math.inf):
    """First time in [t_from, t_to) with s > threshold, else None."""
    m = (t >= t_from) & (t < t_to) & (s > threshold)
    i = int(np.argmax(m)) if len(m) else 0
    return float(t[i]) if len(m) and m[i] else None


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
    """The three statistics of residual ``r`` whitened by its mean and covariance over the
    steps ``calib_mask`` only (the white-residual assumption; kept for the comparison)."""
    mu, cov = calibrate(np.asarray(r)[calib_mask])
    q = whitened(r, mu, cov)
    n = np.asarray(r).shape[1]
    return {"norm": norm_statistic(r), "chi2": chi2_statistic(q, window), "cusum": cusum_statistic(q, n, drift)}
