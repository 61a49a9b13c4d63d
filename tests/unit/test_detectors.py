"""Channel noise (formation_law.noise) and the residual detectors (formation_law.detectors)
against facts that do not come from this code: Gaussian statistics, chi-square quantiles,
brute-force counting."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_law.detectors import (
    calibrate,
    chi2_quantile,
    chi2_statistic,
    cusum_statistic,
    first_crossing,
    upcrossings,
    whitened,
)
from formation_law.noise import BLOCK, ChannelNoise

pytestmark = pytest.mark.unit


def test_noise_is_a_function_of_seed_stream_and_step():
    a = ChannelNoise(5, 1, [0.1] * 7, [1.0, 2.0])
    fwd = [a.sensors(k, [0.0] * 7) + a.actuators(k, (0.0, 0.0)) for k in range(3 * BLOCK)]
    b = ChannelNoise(5, 1, [0.1] * 7, [1.0, 2.0])
    back = [b.sensors(k, [0.0] * 7) + b.actuators(k, (0.0, 0.0)) for k in reversed(range(3 * BLOCK))][::-1]
    assert fwd == back
    x = np.array(fwd)
    n = len(x)  # mean within 4 standard errors, deviation within 10 %
    assert np.all(np.abs(x.mean(axis=0)) < 4 * np.array([0.1] * 7 + [1.0, 2.0]) / math.sqrt(n))
    np.testing.assert_allclose(x.std(axis=0), [0.1] * 7 + [1.0, 2.0], rtol=0.1)
    other = ChannelNoise(5, 2, [0.1] * 7)
    assert other.sensors(3, [0.0] * 7) != a.sensors(3, [0.0] * 7)
    # one channel's deviation does not change another's draw
    c = ChannelNoise(5, 1, [0.1, 0.0, 0.1, 0.1, 0.1, 0.1, 0.1])
    assert c.sensors(7, [0.0] * 7)[0] == a.sensors(7, [0.0] * 7)[0] and c.sensors(7, [1.0] * 7)[1] == 1.0


def test_zero_noise_adds_nothing():
    z = ChannelNoise(1, 0, [0.0] * 7)
    vals = (0.1, -0.0, 1e-300, 3.0, 4.0, 5.0, 6.0)
    assert z.sensors(10, vals) == vals and z.actuators(10, (-0.0, 2.0)) == (-0.0, 2.0)
    with pytest.raises(ValueError):
        ChannelNoise(1, 0, [0.1] * 6 + [-1.0])


@pytest.mark.parametrize("dof,p", [(10, 0.99), (50, 0.999), (200, 0.9999)])
def test_chi2_quantile_against_sampling(dof, p):
    rng = np.random.default_rng(dof)
    draws = rng.chisquare(dof, 400_000)
    q = chi2_quantile(dof, p)
    assert abs((draws > q).mean() - (1 - p)) < 4 * math.sqrt(p * (1 - p) / len(draws)) + 0.02 * (1 - p)


def test_chi2_detector_false_alarm_rate_on_white_gaussian_residuals():
    rng = np.random.default_rng(3)
    cov = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.2], [0.0, 0.2, 0.5]])
    r = rng.multivariate_normal([1.0, -2.0, 0.5], cov, size=200_000)
    mu, c = calibrate(r[:20_000])
    q = whitened(r[20_000:], mu, c)
    assert abs(q.mean() - 3) < 0.03  # chi-square(3) has mean 3
    g = chi2_statistic(q, 10)[10:]
    rate = (g > chi2_quantile(30, 0.99)).mean()
    assert 0.007 < rate < 0.013  # windows overlap: a looser band than independent draws


def test_cusum_detects_a_mean_shift_when_the_slack_says():
    q = np.full(100, 5.0 + 1.0 + 0.5)  # n = 5, drift 1: grows 0.5 per step
    s = cusum_statistic(q, 5, 1.0)
    assert s[0] == 0.5 and s[9] == 5.0
    t = np.arange(100) * 0.01
    assert first_crossing(t, s, 5.0 - 1e-9, 0.0) == pytest.approx(0.09)
    assert np.all(cusum_statistic(np.full(50, 5.0), 5, 1.0) == 0.0)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=1, max_size=60), st.lists(st.floats(-6, 6), min_size=1, max_size=8))
def test_upcrossings_equal_brute_force(series, thresholds):
    s = np.array(series)
    got = upcrossings(s, thresholds)
    for thr, n in zip(thresholds, got):
        above, count = False, 0
        for x in s:
            if x > thr and not above:
                count += 1
            above = x > thr
        assert n == count
