"""Portable mode in third-party masters (issue: interop): every shipped scenario, exported
in portable mode, run in libcosim and in ecos gives this master's alarm and aux-alarm times
and trajectories bit for bit (no output depends on an input, and the FMUs snap a master's
time to t0 + n h); fmpy's SSP runner (which sets every input to 0 before the first step)
agrees on the alarm times within one step. In standard mode the same hosts raise false
alarms at arming (one step of lag per feedthrough link), which portable mode removes.
``scripts/hosts.py`` prints the whole table."""

import pytest

from orchestrator.model.scenario import shipped_scenarios
from orchestrator.run.hostcheck import compare

SCENARIOS = [p.stem for p in shipped_scenarios()]
# the short version for CI: no attack, FDI on every robot with mitigation, both covert cases
# (scripts/hosts.py runs all seven; the closing note of the interop issue quotes it)
SHORT = ["attack_free", "paper1_case3", "paper2_covert1", "paper2_covert2"]


@pytest.mark.parametrize("name", SHORT)
def test_portable_export_in_libcosim_and_ecos_is_bit_identical(fmu_dir, name):
    # every attack and alarm of the shipped scenarios is over by 101 s: the attacked ones are
    # compared up to 105 s here, attack_free 10 s past arming (scripts/hosts.py runs them whole;
    # that this master raises no false alarm over the whole run is test_thesis's)
    stop = 20.0 if name == "attack_free" else 105.0
    for run in compare(name, ["libcosim", "ecos"], fmu_dir, portable=True, stop=stop):
        assert run.steps_apart() == 0, (run.host, run.alarms, run.aux_alarms, run.ours)
        assert run.identical(), (run.host, run.pose_diff)
        if name == "attack_free":
            assert all(t is None for t in (*run.alarms.values(), *run.aux_alarms.values()))
        else:
            assert any(t is not None for t in (*run.alarms.values(), *run.aux_alarms.values()))


@pytest.mark.parametrize("host,name", [("fmpy-ssp", "attack_free"), ("fmpy-ssp", "paper1_case2"),
                                       ("container", "paper2_covert2")])
def test_portable_mode_in_fmpy_ssp_runner_and_a_container_alarms_within_one_step(fmu_dir, tmp_path, host, name):
    """Both start from zero inputs (not the outputs at the start): a start transient of a few
    centimetres, gone before arming; the alarms agree within one step."""
    run, = compare(name, [host], fmu_dir, portable=True, stop=20.0 if name == "attack_free" else 90.0, work=tmp_path)
    assert run.steps_apart() <= 1, (run.alarms, run.aux_alarms, run.ours)
    assert max(run.pose_diff.values()) < 0.1, run.pose_diff


def test_standard_export_false_alarms_in_libcosim_that_portable_mode_removes(fmu_dir):
    std, = compare("attack_free", ["libcosim"], fmu_dir, portable=False, stop=20.0)
    assert all(t is not None and 10.0 <= t < 10.2 for t in std.alarms.values()), std.alarms
    assert std.ours["alarms"] == {r: None for r in std.alarms}


def test_omsimulator_resolves_feedthrough_of_the_standard_export(fmu_dir):
    """OMSimulator (where installed: scripts/hosts.py runs the whole scenarios) reads the
    exported SSP with its component names, applies its parameters (leader x(0) = -0.3) and
    resolves direct feedthrough: no false alarm at arming, poses within 1e-9 m."""
    from orchestrator.run.thirdparty import omsimulator

    if omsimulator() is None:
        pytest.skip("OMSimulator is not installed (PATH or FORMATION_OMSIMULATOR)")
    run, = compare("attack_free", ["omsimulator"], fmu_dir, portable=False, stop=12.0)
    assert all(t is None for t in (*run.alarms.values(), *run.aux_alarms.values())), run.alarms
    assert max(run.pose_diff.values()) < 1e-9, run.pose_diff


@pytest.mark.parametrize("model", ["ReferenceCart", "AuxDetector"])
def test_fmi_compliance_checker_passes(fmu_dir, model):
    from orchestrator.run.thirdparty import fmucheck, run_fmucheck

    if fmucheck() is None:
        pytest.skip("the FMI Compliance Checker is not installed (PATH or FORMATION_FMUCHECK)")
    r = run_fmucheck(fmu_dir / f"{model}.fmu", 20.0, 0.01)
    assert r["exit"] == 0 and r["finished"], r["log"]
    assert (r["fmu_reported"], r["warnings"], r["errors"]) == (0, 0, 0), r["log"]
