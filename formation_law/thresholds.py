"""Thresholds for a stated false-alarm rate, for the detectors of
:mod:`formation_law.detectors` on whitened residuals q, and the bounds a count of false alarms
supports.

- :func:`design_threshold`: q iid chi-square(n) (the Gaussian null): for CUSUM the upcrossing
  rate is ``A exp(-theta h)``, ``theta`` the root of ``E exp(theta (q - n - drift)) = 1``
  (Cramer-Lundberg; exact, also for clipped q), ``A`` simulated; for the moving chi-square sum
  ``x P(chi2(n window) > h)``, ``x`` the extremal index, simulated.
- :func:`bootstrap_threshold`: q drawn from the calibration runs' own whitened residuals, in
  blocks (heavy tails and bursts as they come).
- :func:`empirical_threshold`: any statistic (the norm), from the calibration runs' upcrossings.
- :func:`poisson_upper`: the one-sided upper bound on a false-alarm rate.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .detectors import chi2_statistic, cusum_statistic, upcrossings


def clip_level(rank: int, tail: float) -> float:
    """The level q is clipped at: the chi-square(rank) quantile a step exceeds with
    probability ``tail`` (no clipping for 0). One heavy-tailed step then cannot raise an
    alarm on its own; a sustained attack still raises q at every step."""
    from scipy import stats

    return float(stats.chi2.isf(tail, rank)) if tail > 0 else math.inf


def cusum_theta(n: int, drift: float, clip: float = math.inf) -> float:
    """The positive root of E exp(theta (min(q, clip) - n - drift)) = 1 for q ~ chi-square(n),
    with E exp(theta min(q, c)) = (1 - 2 theta)^(-n/2) F(c (1 - 2 theta)) + e^(theta c) (1 - F(c)),
    F the chi-square(n) distribution; by bisection on (0, 1/2)."""
    from scipy import stats

    if drift <= 0:
        raise ValueError("a CUSUM threshold for a false-alarm rate needs drift > 0")

    def f(th):
        log_head = -0.5 * n * math.log1p(-2.0 * th)
        if math.isinf(clip):
            return log_head - th * (n + drift)
        mgf = math.exp(log_head) * stats.chi2.cdf(clip * (1 - 2 * th), n) + math.exp(th * clip) * stats.chi2.sf(clip, n)
        return math.log(mgf) - th * (n + drift)

    lo, hi = 1e-12, 0.5 - 1e-9
    if f(hi) < 0:
        raise ValueError(f"q clipped at {clip:g} hardly exceeds n + drift = {n + drift:g}: clip less")
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


def _null_constant(stat: str, n: int, window: int, drift: float, steps: int, seed: int, clip: float) -> float:
    """The null model's constant, measured on ``steps`` simulated iid chi-square(n) q (clipped
    at ``clip``): for CUSUM A = rate exp(theta h), for chi-square the extremal index
    rate / P(g > h), both at the highest level with at least 200 upcrossings."""
    from scipy import stats

    q = np.minimum(np.random.default_rng(seed).chisquare(n, steps), clip)
    if stat == "cusum":
        s, theta = cusum_statistic(q, n, drift), cusum_theta(n, drift, clip)
        levels = np.linspace(0.0, float(np.max(s)), 400)
    else:
        s = chi2_statistic(q, window)[window:]
        levels = np.linspace(n * window, float(np.max(s)), 400)
    counts = upcrossings(s, levels)
    i = int(np.nonzero(counts >= 200)[0][-1])
    rate = counts[i] / len(s)
    if stat == "cusum":
        return float(rate * math.exp(theta * levels[i]))
    return float(rate / stats.chi2.sf(levels[i], n * window))


@functools.lru_cache(maxsize=64)
def design_threshold(stat: str, n: int, rate_per_step: float, window: int = 20, drift: float = 2.0,
                     clip: float = math.inf, steps: int = 4_000_000, seed: int = 0) -> float:
    """The threshold whose upcrossing rate on whitened residuals (q iid chi-square(n), clipped
    at ``clip``) is ``rate_per_step``: chi-square h = isf(rate / x, n window), CUSUM
    h = log(A / rate) / theta."""
    from scipy import stats

    if not 0.0 < rate_per_step < 0.1:
        raise ValueError(f"a design false-alarm rate of {rate_per_step} per step is outside (0, 0.1)")
    k = _null_constant(stat, n, window, drift, steps, seed, clip)
    if stat == "cusum":
        return max(0.0, math.log(k / rate_per_step) / cusum_theta(n, drift, clip))
    if stat == "chi2":
        return float(stats.chi2.isf(min(rate_per_step / k, 0.5), n * window))
    raise ValueError(f"no null model for statistic {stat!r}")


def _theta_of(samples, n: int, drift: float) -> float:
    """The positive root of mean(exp(theta (q - n - drift))) = 1 over bounded samples q."""
    x = np.asarray(samples, dtype=float) - (n + drift)
    if x.mean() >= 0:
        raise ValueError(f"the calibration's whitened residual has mean {x.mean() + n + drift:.3g} >= n + drift = "
                         f"{n + drift:g}: the CUSUM would drift up without an attack ([score] drift)")
    f = lambda th: math.log(np.mean(np.exp(th * x - th * x.max()))) + th * x.max()  # noqa: E731
    lo, hi = 1e-12, 1.0
    while f(hi) < 0 and hi < 1e6:
        lo, hi = hi, 2.0 * hi
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


def _blocks(runs, steps: int, block: int, rng):
    """``steps`` values: blocks of ``block`` consecutive values from random places of ``runs``."""
    lengths = np.array([len(x) - block + 1 for x in runs])
    k = -(-steps // block)
    which = rng.choice(len(runs), size=k, p=lengths / lengths.sum())
    start = (rng.random(k) * lengths[which]).astype(int)
    return np.concatenate([runs[w][s:s + block] for w, s in zip(which, start)])[:steps]


def bootstrap_threshold(stat: str, samples, n: int, rate_per_step: float, window: int = 20, drift: float = 2.0,
                        clip: float = math.inf, steps: int = 2_000_000, seed: int = 0, block: int = 500) -> float:
    """The threshold whose upcrossing rate is ``rate_per_step`` when q is drawn from the
    calibration's own whitened residuals ``samples`` (one array per run, clipped at ``clip``)
    in blocks of ``block`` consecutive steps, not from a chi-square: heavy-tailed innovations,
    and large ones that come in bursts, raise it as much as they need. CUSUM:
    h = log(A / rate) / theta, theta the root of mean(exp(theta (q - n - drift))) = 1 over the
    samples, A simulated; chi-square: the simulated upcrossing rate, extrapolated where the
    simulation does not reach the rate along the exponential slope of its last decade
    (conservative: the sum's tail falls faster than that)."""
    if not 0.0 < rate_per_step < 0.1:
        raise ValueError(f"a design false-alarm rate of {rate_per_step} per step is outside (0, 0.1)")
    runs = [np.minimum(np.asarray(x, dtype=float), clip) for x in (samples if isinstance(samples, list) else
                                                                    [samples])]
    block = min(block, max(len(x) for x in runs))  # short runs: blocks as long as they are
    runs = [x for x in runs if len(x) >= block]
    if block < max(window, 2):
        raise ValueError(f"the calibration runs are {block} steps long from arming, fewer than the window ({window})")
    q = np.concatenate(runs)
    sim = _blocks(runs, steps, block, np.random.default_rng(seed))
    if stat == "cusum":
        theta = _theta_of(q, n, drift)
        s = cusum_statistic(sim, n, drift)
        levels = np.linspace(0.0, float(np.max(s)), 400)
    elif stat == "chi2":
        s = chi2_statistic(sim, window)[window:]
        levels = np.linspace(float(np.mean(q)) * window, float(np.max(s)), 400)
    else:
        raise ValueError(f"no null model for statistic {stat!r}")
    counts = upcrossings(s, levels)
    target = rate_per_step * len(s)
    ok = np.nonzero(counts >= 200)[0]
    if not len(ok):  # a residual without noise (q about 0): above anything it reaches by one step's worth
        return float(np.max(s)) + (n * window if stat == "chi2" else n + drift)
    i = int(ok[-1])
    if stat == "cusum":
        return max(0.0, float(levels[i] + math.log(counts[i] / target) / theta))
    if counts[i] <= target:  # resolved: interpolate log(count) between the two levels around it
        j = int(np.nonzero(counts <= target)[0][0])
        k = max(j - 1, 0)
        if counts[j] == 0 or counts[k] == counts[j]:
            return float(levels[j])
        w = (math.log(counts[k]) - math.log(target)) / (math.log(counts[k]) - math.log(counts[j]))
        return float(levels[k] + w * (levels[j] - levels[k]))
    fit = ok[counts[ok] <= 10 * counts[i]]
    slope = np.polyfit(levels[fit], np.log(counts[fit]), 1)[0] if len(fit) >= 3 else -1.0 / max(levels[i], 1e-12)
    return float(levels[i] + math.log(counts[i] / target) / -min(slope, -1e-12))


def empirical_threshold(segments, rate_per_step: float) -> float:
    """The lowest level h such that no level from h on is crossed upward (s > h after s <= h)
    more than ``rate_per_step`` times per step over the calibration segments (exact: the count
    changes only at the values of s). Where that allows fewer than 20 crossings, the level is
    extrapolated from the crossings' exponential tail (the levels crossed 5 to 500 times), never
    below the exact one: the data alone cannot resolve a rate they are too short to see."""
    segs = [np.asarray(s, dtype=float) for s in segments if len(s)]
    steps = sum(len(s) for s in segs)
    target = rate_per_step * steps
    cand = np.unique(np.concatenate(segs))
    counts = np.zeros(len(cand), dtype=np.int64)
    for s in segs:
        counts += upcrossings(s, cand)
    worst_above = np.maximum.accumulate(counts[::-1])[::-1]
    exact = float(cand[int(np.nonzero(worst_above <= math.floor(target))[0][0])])
    if target >= 20:
        return exact
    tail = (worst_above >= 5) & (worst_above <= 500)
    if len(np.unique(worst_above[tail])) < 5:
        return exact
    b, a = np.polyfit(cand[tail], np.log(worst_above[tail]), 1)
    return max(exact, float((math.log(target) - a) / b)) if b < 0 else exact


def poisson_upper(count: int, exposure: float, confidence: float = 0.95) -> float:
    """One-sided upper confidence bound on a Poisson rate after ``count`` events in
    ``exposure`` (chi-square(2 count + 2) quantile / 2 / exposure; 3.0 / exposure at 0)."""
    from scipy import stats

    if exposure <= 0:
        return math.inf
    return float(stats.chi2.ppf(confidence, 2 * count + 2) / 2.0 / exposure)
