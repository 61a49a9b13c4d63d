"""The whitened chi-square and CUSUM detectors (formation_law.detectors) against synthetic
residuals whose statistics are known: white, AR(1) with phi = 0.995, and AR(1) around a
slowly drifting mean. Each threshold is set for a design false-alarm rate from attack-free
calibration runs only; the rate measured on other runs must be within a factor 2 of it, where
the white-residual method (mean and covariance of 2 s of the same run) is off by orders of
magnitude."""

import math

import numpy as np
import pytest
from scipy import signal

from formation_law import detectors as det
from formation_law import thresholds as fa

pytestmark = pytest.mark.unit

N, STEPS, CAL_RUNS, EVAL_RUNS = 4, 20_000, 8, 60
RATE = 1e-4  # design false alarms per step: 120 expected upcrossings in the 1.2 M evaluation steps
HOURLY = 0.01 / 3600  # the default: 1 per hour at 100 Hz
WINDOW, DRIFT = 20, 2.0
MIX = np.array([[1.0, 0.0, 0.0, 0.0], [0.6, 0.8, 0.0, 0.0], [0.0, 0.3, 0.9, 0.0], [0.2, 0.0, 0.4, 0.7]])


def _runs(kind: str, count: int, seed: int):
    rng = np.random.default_rng(seed)
    t = np.arange(STEPS) * 0.01
    out = []
    for _ in range(count):
        e = rng.standard_normal((STEPS, N)) @ MIX.T
        if kind == "white":
            r = e
        else:  # phi 0.995 on every component: stationary deviation 10x the innovation's
            r = signal.lfilter([1.0], [1.0, -0.995], e, axis=0)
        if kind == "drift":  # the same slow motion-driven mean in every run, 3x the deviation
            r = r + 30.0 * np.sin(2 * math.pi * t / 150.0)[:, None] * np.array([1.0, -0.5, 0.3, 0.8])
        out.append(r)
    return out


def _rates(kind: str, clip: float = math.inf):
    cal, mean = det.leave_one_out(_runs(kind, CAL_RUNS, 1))
    w = det.fit_whitener(cal)
    hc = fa.design_threshold("chi2", N, RATE, WINDOW, DRIFT, clip)
    hs = fa.design_threshold("cusum", N, RATE, WINDOW, DRIFT, clip)
    counts, old, steps = np.zeros(2), np.zeros(2), 0
    old_chi2 = det.chi2_quantile(N * WINDOW, 1.0 - RATE)  # the white-residual method at the same rate
    for r in _runs(kind, EVAL_RUNS, 2):
        q = np.minimum(w.q(det.deviations(r, mean))[w.order:], clip)
        counts += [det.upcrossings(det.chi2_statistic(q, WINDOW)[WINDOW:], [hc])[0],
                   det.upcrossings(det.cusum_statistic(q, N, DRIFT), [hs])[0]]
        st = det.statistics(r, np.arange(STEPS) < 200, WINDOW, DRIFT)
        old += [det.upcrossings(st["chi2"][200:], [old_chi2])[0], det.upcrossings(st["cusum"][200:], [hs])[0]]
        steps += len(q)
    return w, counts / steps, old / steps


@pytest.mark.parametrize("kind,clip", [("white", math.inf), ("ar1", math.inf), ("drift", math.inf),
                                       ("ar1", fa.clip_level(N, 1e-3))])
def test_whitened_detectors_meet_their_design_false_alarm_rate(kind, clip):
    """(the last case clips q at its 1e-3 tail, far harder than the 1e-5 the campaigns use)"""
    w, rates, old = _rates(kind, clip)
    assert (w.order == 0) if kind == "white" else (w.order >= 1)
    for name, rate in zip(("chi2", "cusum"), rates):
        assert RATE / 2 <= rate <= 2 * RATE, f"{kind} {name}: {rate:.3g} per step against a design {RATE:g}"
    if kind != "white":  # the white-residual method on the coloured ones: outside the factor 2
        assert old[0] > 2 * RATE, old


@pytest.mark.parametrize("kind", ["ar1", "drift"])
def test_at_one_false_alarm_per_hour_the_white_residual_method_is_off_by_orders_of_magnitude(kind):
    cal, mean = det.leave_one_out(_runs(kind, CAL_RUNS, 1))
    w = det.fit_whitener(cal)
    hc, hs = (fa.design_threshold(s, N, HOURLY, WINDOW, DRIFT) for s in ("chi2", "cusum"))
    old_chi2 = det.chi2_quantile(N * WINDOW, 1.0 - HOURLY)
    new, old, steps = np.zeros(2), 0, 0
    for r in _runs(kind, EVAL_RUNS, 2):
        q = w.q(det.deviations(r, mean))[w.order:]
        new += [det.upcrossings(det.chi2_statistic(q, WINDOW)[WINDOW:], [hc])[0],
                det.upcrossings(det.cusum_statistic(q, N, DRIFT), [hs])[0]]
        old += det.upcrossings(det.statistics(r, np.arange(STEPS) < 200, WINDOW, DRIFT)["chi2"][200:], [old_chi2])[0]
        steps += len(q)
    expected = HOURLY * steps  # 3.3 in 1.2 M steps (3.3 h)
    assert np.all(new <= 10), new  # P(Poisson(3.3) > 10) < 1e-3
    assert old > 100 * expected, (old, expected)


def test_var_fit_recovers_a_known_ar1():
    rng = np.random.default_rng(5)
    e = rng.standard_normal((200_000, 2))
    d = signal.lfilter([1.0], [1.0, -0.9], e, axis=0) + 3.0 * 0.1  # mean 0.3 / (1 - 0.9) ... plus 0.3
    w = det.fit_whitener([d], max_order=4)
    assert w.order == 1
    np.testing.assert_allclose(w.coef[:, :2], 0.9 * np.eye(2), atol=0.005)
    np.testing.assert_allclose(w.cov, np.eye(2), atol=0.01)


def test_cusum_theta_solves_its_equation_and_lindley_equals_the_recursion():
    th = fa.cusum_theta(5, 2.0)
    assert abs((1 - 2 * th) ** -2.5 * math.exp(-th * 7.0) - 1.0) < 1e-9
    q = np.random.default_rng(0).chisquare(5, 5000) * 1.3
    s, ref = 0.0, []
    for x in q:
        s = max(0.0, s + x - 7.0)
        ref.append(s)
    np.testing.assert_allclose(det.cusum_statistic(q, 5, 2.0), ref, atol=1e-9)


def test_clipped_cusum_theta_solves_its_equation():
    q = np.random.default_rng(1).chisquare(4, 4_000_000)
    for clip in (12.0, 15.0, math.inf):
        th = fa.cusum_theta(4, 2.0, clip)
        m = np.mean(np.exp(th * (np.minimum(q, clip) - 6.0)))
        assert abs(m - 1.0) < 0.01, (clip, th, m)
    assert fa.cusum_theta(4, 2.0, 12.0) > fa.cusum_theta(4, 2.0)  # clipped: a lighter tail
    with pytest.raises(ValueError, match="clip less"):
        fa.cusum_theta(4, 2.0, 7.0)


def test_poisson_upper_bound():
    assert fa.poisson_upper(0, 1.0) == pytest.approx(-math.log(0.05), rel=1e-9)  # 2.996 / T
    # the bound is the rate at which seeing <= k events has probability 5 %
    from scipy import stats
    for k in (1, 4, 20):
        lam = fa.poisson_upper(k, 2.0) * 2.0
        assert stats.poisson.cdf(k, lam) == pytest.approx(0.05, rel=1e-6)


def test_empirical_threshold_is_crossed_at_most_at_the_rate():
    rng = np.random.default_rng(3)
    segs = [signal.lfilter([1.0], [1.0, -0.99], rng.standard_normal(50_000)) for _ in range(4)]
    h = fa.empirical_threshold(segs, 1e-4)  # 20 upcrossings allowed in 200,000 steps
    assert sum(det.upcrossings(s, [h])[0] for s in segs) <= 20
    below = np.nextafter(h, -np.inf)
    assert sum(det.upcrossings(s, [below])[0] for s in segs) > 20 or h == min(s.min() for s in segs)
    # too short to show 1e-7 per step: extrapolated above the maximum, and on 2 M new steps of
    # the same process crossed at most at about that rate (the exponential tail is conservative)
    h = fa.empirical_threshold(segs, 1e-6)
    assert h > max(s.max() for s in segs)
    new = [signal.lfilter([1.0], [1.0, -0.99], rng.standard_normal(200_000)) for _ in range(10)]
    assert sum(det.upcrossings(s, [h])[0] for s in new) <= 2 * 1e-6 * 2_000_000 + 2


def _heavy_runs(count: int, seed: int):
    """AR(1), phi 0.995, driven by Student-t(3) innovations: q far from chi-square in its tail."""
    rng = np.random.default_rng(seed)
    return [signal.lfilter([1.0], [1.0, -0.995], rng.standard_t(3, (STEPS, 2)) @ MIX[:2, :2].T, axis=0)
            for _ in range(count)]


def test_heavy_tailed_innovations_meet_the_rate_with_the_bootstrap_null():
    """Thresholds from the calibration's own q (block bootstrap) hold the design rate within a
    factor 2 on heavy-tailed innovations, where the chi-square null model is far off."""
    cal, mean = det.leave_one_out(_heavy_runs(CAL_RUNS, 1))
    w = det.fit_whitener(cal)
    qs = [w.q(d)[w.order:] for d in cal]
    scale = det.time_scale(qs, w.rank, 50)
    clip = fa.clip_level(w.rank, 1e-5)
    qs = det.scaled_out_of_sample(qs, w.rank, 50, clip)
    boot = {s: fa.bootstrap_threshold(s, qs, w.rank, RATE, WINDOW, DRIFT, clip) for s in ("chi2", "cusum")}
    model = {s: fa.design_threshold(s, w.rank, RATE, WINDOW, DRIFT, clip) for s in ("chi2", "cusum")}
    counts = {("boot", s): 0 for s in boot} | {("model", s): 0 for s in model}
    steps = 0
    for r in _heavy_runs(EVAL_RUNS, 2):
        q = np.minimum(w.q(det.deviations(r, mean))[w.order:] / scale[:STEPS - w.order], clip)
        stats = {"chi2": det.chi2_statistic(q, WINDOW)[WINDOW:], "cusum": det.cusum_statistic(q, w.rank, DRIFT)}
        for (how, s) in counts:
            counts[(how, s)] += int(det.upcrossings(stats[s], [(boot if how == "boot" else model)[s]])[0])
        steps += len(q)
    rates = {k: v / steps for k, v in counts.items()}
    for s in ("chi2", "cusum"):
        assert RATE / 2 <= rates[("boot", s)] <= 2 * RATE, rates
        assert rates[("model", s)] > 2 * RATE, rates  # the chi-square null: too many
