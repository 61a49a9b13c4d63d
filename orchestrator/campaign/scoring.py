"""The one scoring path of the detectors: calibration on attack-free runs, statistics and
scores of a run's stored residual series, threshold sweeps over many runs.

Per robot and residual (``obs``: the observer's x_hat - y, 5 components; ``aux``: the
auxiliary Z_hat - Z, 4 components), from the residual's arming on:

- ``thesis``: ||r|| against the scenario's fixed threshold (the thesis's detector);
- ``norm``: ||r|| against the level that attack-free calibration runs cross at the design
  false-alarm rate (:func:`formation_law.detectors.empirical_threshold`);
- ``chi2`` and ``cusum``: on the innovations of r (the calibration runs' mean trajectory
  removed, a VAR whitening filter fitted on them, a time-varying scale, clipping), thresholds
  for the design rate with q drawn from the calibration runs' own whitened residuals
  (:func:`formation_law.detectors.bootstrap_threshold`).

The claim is at most ``fa_per_hour`` false alarms per hour per robot; the thresholds are set for
``design_factor`` times that, so that a few attack-free hours can support the claim. :func:`calibrate` builds a
:class:`Model` from the calibration runs of one noise level; :func:`score_series` scores one
robot of one run: the campaign's table, its report and the re-scoring test all call it on the
same series. Before a run's attack onset (the whole run without one) every alarm is false; the
attacked robot is detected when its statistic crosses the threshold within ``delay_bound``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cosim_core import checks
from formation_law import detectors as det
from formation_law import thresholds as th

VERSION = 4  # of the scoring method: rows scored by another version are re-scored from their series
KINDS = {"obs": ("ctrl", 5), "aux": ("aux", 4)}
DETECTORS = ("thesis", "norm", "chi2", "cusum")
STATISTIC = {"thesis": "norm", "norm": "norm", "chi2": "chi2", "cusum": "cusum"}


@dataclass(frozen=True)
class ScoreConfig:
    """``[score]`` of a campaign file."""

    window: int = checks.opt(20, checks.whole(1, 100_000))  # [steps] chi-square window
    drift: float = checks.opt(2.0, checks.real(0.0, 1e9, lo_open=True))  # CUSUM slack per step beyond n
    delay_bound: float = checks.opt(2.0, checks.real(0.0, 1e9, lo_open=True))  # [s] a detection counts
    fa_per_hour: float = checks.opt(1.0, checks.real(0.0, 1e6, lo_open=True))  # the claim: false alarms/h/robot
    design_factor: float = checks.opt(0.05, checks.real(0.0, 1.0, lo_open=True))  # thresholds for this x the claim
    max_order: int = checks.opt(8, checks.whole(0, 50))  # the whitening VAR's largest order (BIC chooses)
    scale_window: float = checks.opt(0.5, checks.real(0.0, 1e6))  # [s] half width of the time-varying scale
    clip_tail: float = checks.opt(1e-5, checks.real(0.0, 0.1))  # q clipped at its null quantile (0: none)


def rate_per_step(cfg: ScoreConfig, dt: float) -> float:
    """The design false-alarm rate per step: ``design_factor`` x the claimed ``fa_per_hour``, so
    that a campaign of a few attack-free hours sees none and supports the claim at 95 %."""
    return cfg.fa_per_hour * cfg.design_factor * dt / 3600.0


def residuals(res, robot: str, kind: str):
    """(steps x n) residual of ``robot`` from a result recorded with ``record = "detectors"``."""
    comp, n = KINDS[kind]
    idx = {c: j for j, c in enumerate(res.columns)}
    return res.data[:, [idx[f"{robot}.{comp}.residual[{i}]"] for i in range(1, n + 1)]].astype(float)


def series_residual(tab, robot: str, kind: str):
    """(steps x n) residual of ``robot`` from a stored series table (pyarrow or dict of arrays)."""
    col = (lambda k: np.asarray(tab[k], dtype=float)) if isinstance(tab, dict) else \
        (lambda k: tab.column(k).to_numpy())
    return np.column_stack([col(f"{robot}.{kind}[{i}]") for i in range(1, KINDS[kind][1] + 1)])


@dataclass(frozen=True)
class Model:
    """What calibration found for one robot's residual at one noise level."""

    mean: np.ndarray  # (steps x n) the calibration runs' mean residual from arming on
    whitener: det.Whitener
    scale: np.ndarray  # (steps,) the calibration runs' mean q per step (det.time_scale)
    clip: float  # q / scale clipped there (th.clip_level)
    thresholds: dict  # detector -> threshold
    runs: int  # calibration runs
    hours: float  # calibration time
    crossings: dict  # detector -> upcrossings of its threshold in the calibration runs


def statistics(r, model: Model, cfg: ScoreConfig) -> dict:
    """norm, chi2 and cusum series of residual ``r`` (from arming on)."""
    q = np.minimum(model.whitener.q(det.deviations(r, model.mean)) / model.scale[:len(r)], model.clip)
    return {"norm": det.norm_statistic(r), "chi2": det.chi2_statistic(q, cfg.window),
            "cusum": det.cusum_statistic(q, model.whitener.rank, cfg.drift)}


def calibrate(residuals_, dt: float, thesis_threshold: float, cfg: ScoreConfig, steps: int | None = None) -> Model:
    """A :class:`Model` from attack-free runs' residuals (each steps x n from arming on);
    ``steps``: the longest run it will score (the mean trajectory kept that long)."""
    rs = [np.asarray(r, dtype=float) for r in residuals_]
    loo, mean = det.leave_one_out(rs)
    w = det.fit_whitener(loo, cfg.max_order)
    n, rate = w.rank, rate_per_step(cfg, dt)
    qs = [w.q(d) for d in loo]
    scale = det.time_scale(qs, n, int(round(cfg.scale_window / dt)))
    clip = th.clip_level(n, cfg.clip_tail)
    qs = det.scaled_out_of_sample(qs, n, int(round(cfg.scale_window / dt)), clip)
    pooled = [q[w.order:] for q in qs]
    thr = {"thesis": float(thesis_threshold),
           "norm": th.empirical_threshold([det.norm_statistic(r) for r in rs], rate),
           "chi2": th.bootstrap_threshold("chi2", pooled, n, rate, cfg.window, cfg.drift, clip),
           "cusum": th.bootstrap_threshold("cusum", pooled, n, rate, cfg.window, cfg.drift, clip)}
    crossings = {d: 0 for d in DETECTORS}
    for q, r in zip(qs, rs):
        st = {"norm": det.norm_statistic(r), "chi2": det.chi2_statistic(q, cfg.window),
              "cusum": det.cusum_statistic(q, n, cfg.drift)}
        for d in DETECTORS:
            crossings[d] += int(det.upcrossings(st[STATISTIC[d]], [thr[d]])[0])
    cut = slice(0, steps) if steps else slice(None)
    return Model(mean[cut], w, scale[cut], clip, thr, len(rs), sum(len(r) for r in rs) * dt / 3600.0, crossings)


def score_series(t, r, model: Model, onset, clean_until: float, cfg: ScoreConfig) -> dict:
    """One robot of one run, from its series (``t`` from arming on): per detector its
    threshold, the false alarms in [t_0, clean_until), the delay after ``onset`` (None: the
    robot is not attacked) and whether it is within the bound; the monitored seconds."""
    stats = statistics(r, model, cfg)
    seg = t < clean_until
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    out = {"monitored_s": float(seg.sum() * dt)}
    for d in DETECTORS:
        s, h = stats[STATISTIC[d]], model.thresholds[d]
        out[f"{d}_threshold"] = float(h)
        out[f"{d}_false_alarms"] = int(det.upcrossings(s[seg], [h])[0]) if seg.any() else 0
        if onset is None:
            out[f"{d}_delay"], out[f"{d}_detected"] = None, None
        else:
            tc = det.first_crossing(t, s, h, onset)
            out[f"{d}_delay"] = None if tc is None else tc - onset
            out[f"{d}_detected"] = tc is not None and tc - onset <= cfg.delay_bound
    return out


def sweep(entries, grid) -> dict:
    """Threshold factors ``grid`` swept over ``entries`` (t, s / its threshold, clean_until,
    onset or None for an attack-free robot-run, delay bound): false alarms per hour of
    attack-free time, the fraction of attack-free robot-runs with a false alarm, the fraction
    of attacked ones detected within the bound, and the detection delays (NaN: none)."""
    grid = np.asarray(grid, dtype=float)
    fa, runs_fa, hours, n_clean = np.zeros(len(grid)), np.zeros(len(grid)), 0.0, 0
    detected, delays = [], []
    for t, s, clean_until, onset, bound in entries:
        seg = t < clean_until
        if seg.any():
            c = det.upcrossings(s[seg], grid)
            fa += c
            runs_fa += c > 0
            hours += seg.sum() * (t[1] - t[0]) / 3600.0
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


FACTORS = np.concatenate(([0.0], np.geomspace(1e-3, 1e3, 241)))  # threshold factors swept
FACTORS[np.argmin(np.abs(FACTORS - 1.0))] = 1.0  # the design threshold itself


__all__ = ["ScoreConfig", "Model", "DETECTORS", "STATISTIC", "KINDS", "residuals", "series_residual",
           "statistics", "calibrate", "score_series", "sweep", "auc", "rate_per_step", "FACTORS"]
