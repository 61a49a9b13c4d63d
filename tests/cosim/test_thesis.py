"""The thesis reproduced: every shipped scenario co-simulated once (10 ms step, 0-150 s) by
the main job (`formation run all`), then its claims checked against the written results."""

import json

import numpy as np
import pytest

from orchestrator.cli import main
from tests.helpers import load_results

ONSET = {"paper1_case1": 90.0, "paper1_case2": 80.0, "paper2_covert1": 90.0, "paper2_covert2": 80.0}
ATTACKED = {"paper1_case1": "leader", "paper1_case2": "f1", "paper2_covert1": "leader", "paper2_covert2": "f1"}
ROBOTS = ("leader", "f1", "f2")


def summary(run_all, name):
    return json.loads((run_all / name / "summary.json").read_text())


def series(run_all, name):
    return load_results(run_all / name / "results.csv")[1]


def test_outputs_written(run_all):
    for name in ("attack_free", *ONSET, "paper1_case3", "paper1_case3_nomit"):
        d = run_all / name
        for f in ("results.csv", "metadata.json", "summary.json"):
            assert (d / f).is_file(), (name, f)
        for fig in ("trajectories", "tracking_error_norms", "residual_norms", "aux_residual_norms",
                    "nn_weight_norms"):
            assert (d / "figures" / f"{fig}.png").stat().st_size > 5000
        meta = json.loads((d / "metadata.json").read_text())
        assert meta["step"] == 0.01 and meta["stop"] == 150.0 and meta["status"] == "ok"
        assert meta["versions"]["fmpy"] and meta["versions"]["fmu_core"]
        s = series(run_all, name)
        assert s["time"][-1] == pytest.approx(150.0) and len(s["time"]) == 3001
    for name in ("paper2_covert1", "paper2_covert2"):
        assert (run_all / name / "figures" / "covert_estimation_error.png").is_file()
    report = (run_all / "report.md").read_text()
    assert "| paper2_covert2 | f1 | covert |" in report and "## Mitigation" in report


def test_attack_free_residual_far_below_attacked_peaks(run_all):
    free = series(run_all, "attack_free")
    t = free["time"]
    peaks = [summary(run_all, n)["robots"][ATTACKED[n]]["residual_peak_after_onset"]
             for n in ("paper1_case1", "paper1_case2")]
    assert min(peaks) > 0.1
    s = summary(run_all, "attack_free")
    for r in ROBOTS:
        late = free[f"{r}.ctrl.residual.norm"][(t >= 60) & (t <= 150)].max()
        assert late <= min(peaks) / 100, (r, late)
        assert s["robots"][r]["alarm_time"] is None and s["robots"][r]["aux_alarm_time"] is None


@pytest.mark.parametrize("name", ["paper1_case1", "paper1_case2"])
def test_paper1_fdi_detected_by_attacked_robot_only(run_all, name):
    s, onset, victim = summary(run_all, name), ONSET[name], ATTACKED[name]
    v = s["robots"][victim]
    assert onset <= v["residual_first_above_0.1"] <= onset + 1.0
    assert onset <= v["alarm_time"] <= onset + 0.1
    for r in ROBOTS:
        if r != victim:
            assert s["robots"][r]["alarm_time"] is None, r


def test_paper1_case3_mitigation_halves_tracking_error(run_all):
    mit, base = series(run_all, "paper1_case3"), series(run_all, "paper1_case3_nomit")
    s = summary(run_all, "paper1_case3")
    from orchestrator.report.analysis import robot_series  # noqa: F401  (the metric's definition)

    for r in ROBOTS:
        i = s["robots"][r]
        assert i["mitigation_active_end"] and i["nn_weight_norm_end"] > 0
        # switched on 5 s after the robot's own alarm
        active = mit[f"{r}.ctrl.mitigation.active"]
        t_on = mit["time"][np.argmax(active > 0.5)]
        assert t_on == pytest.approx(i["alarm_time"] + 5.0, abs=0.06)
    # mean true tracking-error norm over 130-150 s: the report's figure of merit
    a = summary(run_all, "paper1_case3")["robots"]
    b = summary(run_all, "paper1_case3_nomit")["robots"]
    for r in ROBOTS:
        assert a[r]["mean_tracking_error_last_20s"] <= 0.5 * b[r]["mean_tracking_error_last_20s"], r
    assert base["time"][-1] == 150.0


@pytest.mark.parametrize("name", ["paper2_covert1", "paper2_covert2"])
def test_paper2_covert_attack_invisible_to_residual_seen_by_aux(run_all, name):
    s, onset, victim = summary(run_all, name), ONSET[name], ATTACKED[name]
    free = summary(run_all, "attack_free")
    v = s["robots"][victim]
    assert v["alarm_time"] is None  # the residual the robot sees never alarms
    assert v["residual_peak_after_onset"] < 1e-9
    assert onset < v["true_estimation_error_above_1m_at"] <= onset + 10.0
    # the formation's heading changes for good: the attacked robot ends far off the cart's
    # heading, where the attack-free run ends on it
    assert abs(v["heading_offset_end_deg"]) > 10.0
    assert abs(free["robots"][victim]["heading_offset_end_deg"]) < 0.1
    assert onset <= v["aux_alarm_time"] <= onset + 0.1
    for r in ROBOTS:
        if r != victim:
            assert s["robots"][r]["aux_alarm_time"] is None, r


def test_exported_ssp_runs_in_libcosim_like_this_master(run_all, fmu_dir, tmp_path):
    from orchestrator.run.thirdparty import run_libcosim

    ssp = tmp_path / "covert1.ssp"
    assert main(["export", "paper2_covert1", "--out", str(ssp), "--fmus", str(fmu_dir)]) == 0
    rec = [(f"{r}.plant", v) for r in ROBOTS for v in ("pose.x", "pose.y")] + [("leader.aux", "residual.norm")]
    t, lc = run_libcosim(ssp, 0.01, 150.0, rec)
    ours = series(run_all, "paper2_covert1")
    idx = np.searchsorted(t, ours["time"][1:] - 1e-9)
    for j, (c, v) in enumerate(rec[:-1]):
        # libcosim reads outputs once per step and does not resolve direct feedthrough: each
        # feedthrough link in the loop lags one step. The trajectories still agree within
        # 0.25 m over 150 s (0.03 m before the attack)
        diff = np.abs(lc[idx, j] - ours[f"{c}.{v}"][1:])
        assert diff.max() < 0.25, (c, v, diff.max())
        assert diff[ours["time"][1:] < 90].max() < 0.25
        assert diff[(ours["time"][1:] > 60) & (ours["time"][1:] < 90)].max() < 0.03
    # the covert attack's signature in the leader's auxiliary residual: same peak within 2 %
    assert lc[:, -1].max() == pytest.approx(summary(run_all, "paper2_covert1")["robots"]["leader"]["aux_residual_peak"],
                                            rel=0.02)


@pytest.mark.parametrize("host", ["ecos", "libcosim"])
def test_exported_ssp_runs_in_third_party_masters_with_its_parameters(run_all, fmu_dir, tmp_path, host):
    """ecos applies only the parameter set named at init: the export names every component's
    set alike, so all of them apply in ecos as in libcosim (robots start where the scenario
    puts them, the attack happens). 0-100 s against this master; neither resolves direct
    feedthrough (one step of lag per feedthrough link): the issue's tolerances."""
    from orchestrator.run.thirdparty import run_ecos, run_libcosim

    ssp = tmp_path / "covert1.ssp"
    assert main(["export", "paper2_covert1", "--out", str(ssp), "--fmus", str(fmu_dir)]) == 0
    rec = [(f"{r}.plant", v) for r in ROBOTS for v in ("pose.x", "pose.y")] + [("leader.aux", "residual.norm"),
                                                                                ("leader.attacker", "attack.w_v")]
    t, ec = (run_ecos if host == "ecos" else run_libcosim)(ssp, 0.01, 100.0, rec)
    ours = series(run_all, "paper2_covert1")
    keep = (ours["time"] > 0) & (ours["time"] <= 100.0 + 1e-9)
    idx = np.searchsorted(t, ours["time"][keep] - 1e-9)
    tol = {"leader": 0.05, "f1": 0.25, "f2": 0.25}
    for j, (c, v) in enumerate(rec[:-2]):
        diff = np.abs(ec[idx, j] - ours[f"{c}.{v}"][keep])
        assert diff.max() < tol[c.split(".")[0]], (c, v, diff.max())
    assert ec[:, -1].max() == pytest.approx(0.5)  # the attack's offset: the attacker's parameters applied
    peak = summary(run_all, "paper2_covert1")["robots"]["leader"]["aux_residual_peak"]
    assert ec[:, -2].max() == pytest.approx(peak, rel=0.05)
