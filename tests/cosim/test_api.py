"""The Python API (formation_cosim): a run kept in memory equals the same run written by the
runner, bit for bit; a parameter set through the API reaches the FMU (the alarm follows the
threshold the recorded residual crosses); the tables a notebook reads (pandas, xarray)."""

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

import formation_cosim as fc
from cosim_core.errors import ScenarioError

pytestmark = pytest.mark.cosim


def _api_folders():
    return set(Path(tempfile.gettempdir()).glob("formation_api_*"))


def test_a_run_in_memory_equals_the_run_on_disk_and_leaves_nothing(fmu_dir, tmp_path):
    before = _api_folders()
    mem = fc.run("paper1_case2", stop=82.0, set={"f1.ctrl.detector.threshold": 0.05}, fmus=fmu_dir)
    assert _api_folders() == before  # nothing left on disk
    assert mem.ok and mem.out is None and mem.figures == []
    disk = fc.run("paper1_case2", tmp_path / "o", stop=82.0, set={"f1.ctrl.detector.threshold": 0.05}, fmus=fmu_dir,
                  figures=False)
    on_disk = np.loadtxt(tmp_path / "o" / "results.csv", delimiter=",", skiprows=1)
    assert np.array_equal(mem.result.data, on_disk) and mem.columns == disk.columns
    assert mem.summary["robots"] == disk.summary["robots"]


def test_the_threshold_set_through_the_api_is_the_one_the_alarm_obeys(fmu_dir):
    """f1's alarm is raised when its recorded residual norm first exceeds the threshold given
    to the API (after the arm time), not the scenario's: checked on the series, within the
    recording interval."""
    r = fc.run("paper1_case2", stop=84.0, set={"f1.ctrl.detector.threshold": 0.05}, fmus=fmu_dir)
    df = r.to_pandas()
    assert df.index.name == "time" and df.attrs["units"]["f1.plant.pose.x"] == "m"
    arm = r.scenario.detector.arm_time
    norm = df["f1.ctrl.residual.norm"]
    above = norm[(norm.index >= arm) & (norm > 0.05)]
    alarm = r.summary["robots"]["f1"]["alarm_time"]
    assert len(above) and alarm is not None
    step = df.index[1] - df.index[0]
    assert above.index[0] - step - 1e-9 <= alarm <= above.index[0] + 1e-9, (alarm, above.index[0])
    # the default threshold (0.01) is crossed earlier: the override changed the detector
    default = fc.run("paper1_case2", stop=84.0, fmus=fmu_dir).summary["robots"]["f1"]["alarm_time"]
    assert default < alarm
    ds = r.to_xarray()
    assert ds["f1.plant.pose.x"].attrs["units"] == "m" and np.array_equal(ds["time"].values, df.index.values)
    assert np.array_equal(ds["f1.ctrl.residual.norm"].values, norm.values)


def test_load_changes_and_checks_like_the_command_line(tmp_path):
    sc = fc.load("attack_free", stop=3.0, processes=2)
    assert sc.run.stop == 3.0 and sc.run.processes == 2 and "stop" in sc.run_given
    assert "paper2_covert1" in fc.scenarios() and "detectors" in fc.campaigns()
    with pytest.raises(ScenarioError, match="no scenario named 'nope'"):
        fc.load("nope")
    with pytest.raises(ScenarioError, match="stop"):
        fc.load("attack_free", stop=-1.0)


def test_export_writes_an_ssp_that_runs_to_the_same_numbers(fmu_dir, tmp_path):
    ssp = fc.export("paper2_covert1", tmp_path / "c.ssp", fmus=fmu_dir)
    a = fc.run("paper2_covert1", stop=1.0, fmus=fmu_dir)
    b = fc.run(ssp, stop=1.0, record="all", fmus=fmu_dir)
    for col in ("f1.plant.pose.x", "f1.ctrl.residual.norm", "leader.plant.pose.theta"):
        assert np.array_equal(a.column(col), b.column(col)), col
    assert math.isclose(b.result.time[-1], 1.0)


def test_every_command_reports_one_json_object_with_json(fmu_dir, tmp_path, capsys):
    """``--json`` on every command: stdout is one JSON object (strict: no NaN) that says what the
    text line says; a bad file is in it with its error, and the exit status is unchanged."""
    import json

    from orchestrator.cli import main

    def one(*argv, status=0):
        assert main([*argv, "--json"]) == status, argv
        out = capsys.readouterr().out.strip()
        assert len(out.splitlines()) == 1 or argv[0] == "info", out
        return json.loads(out, parse_constant=lambda c: pytest.fail(f"{argv}: {c} in strict JSON"))

    listed = one("list")
    assert [s["name"] for s in listed["scenarios"]] == fc.scenarios() and listed["campaigns"][0]["name"] == "detectors"
    exported = one("export", "paper2_covert1", "--out", str(tmp_path / "s.ssp"), "--fmus", str(fmu_dir))
    assert exported == {"path": str(tmp_path / "s.ssp"), "components": 13, "connections": 95}
    checked = one("validate", "paper2_covert1", str(tmp_path / "s.ssp"), "nothere", "--fmus", str(fmu_dir), status=2)
    assert [f["ok"] for f in checked["files"]] == [True, True, False] and "nothere" in checked["files"][2]["error"]
    built = one("build-fmus", "--out", str(tmp_path / "fmus"))
    assert sorted(built["fmus"]) == sorted(p.stem for p in fmu_dir.glob("*.fmu")) and len(built["core"]) == 10
    dbc = one("dbc", "paper2_covert1", "f1.ctrl", "--out", str(tmp_path / "f1.dbc"), "--fmus", str(fmu_dir))
    assert dbc["ids"] == [0x100, 0x17F] and (tmp_path / "f1.dbc").is_file()
    ran = one("run", "paper1_case2", "--stop", "81", "--no-figures", "--out", str(tmp_path / "o"),
              "--fmus", str(fmu_dir))
    summary = json.loads((tmp_path / "o" / "paper1_case2" / "summary.json").read_text())
    (entry,) = ran["scenarios"]
    assert entry["status"] == "ok" and ran["exit"] == 0 and entry["error"] is None
    assert entry["alarms"] == {"f1": summary["robots"]["f1"]["alarm_time"]}
    assert entry["line"].startswith("paper1_case2: ok")
    assert one("info", "paper2_covert1", "--fmus", str(fmu_dir))["scenario"] == "paper2_covert1"


def test_a_bad_figure_style_is_one_error_before_anything_runs(tmp_path):
    with pytest.raises(fc.FormationError, match="figure style 'papr'"):
        fc.run("paper2_covert1", tmp_path / "o", stop=1.0, style="papr")
    assert not (tmp_path / "o").exists()


def test_simulate_fmu_is_fmpy_simulate_fmu_with_this_master(fmu_dir):
    """The same call as fmpy's, the same numbers (every output, to the last bit), and
    step_finished ending the run where it says."""
    import fmpy

    fmu = str(fmu_dir / "RobotPlant.fmu")
    kw = dict(stop_time=3.0, start_values={"torque.tau_v": 1.0, "torque.tau_w": -0.2}, output_interval=0.01)
    ours, ref = fc.simulate_fmu(fmu, **kw), fmpy.simulate_fmu(fmu, **kw)
    assert ours.dtype.names == ref.dtype.names and len(ours) == len(ref) == 301
    for name in ref.dtype.names:
        assert np.array_equal(ours[name], ref[name]), name
    assert ref["pose.x"][-1] > 0.1 and ref["pose.theta"][-1] < -0.005  # the start values acted
    calls = []

    def finished(time, recorder):  # fmpy's signature: the time after the step; falsy ends the run
        calls.append(time)
        return time < 1.0 or None

    part = fc.simulate_fmu(fmu, stop_time=3.0, output=["pose.x"], step_finished=finished)
    assert part.dtype.names == ("time", "pose.x") and part["time"][-1] == pytest.approx(1.0)
    assert calls[0] == pytest.approx(0.01) and calls[-1] == pytest.approx(1.0)
    ref_part = fmpy.simulate_fmu(fmu, stop_time=3.0, output=["pose.x"], output_interval=0.01,
                                 step_finished=finished)
    assert np.array_equal(part["pose.x"], ref_part["pose.x"][:len(part)])  # fmpy's own, cut at the same step
    with pytest.raises(fc.FormationError, match="no output named 'pose.z'"):
        fc.simulate_fmu(fmu, stop_time=0.1, output=["pose.z"])


def test_run_into_a_folder_writes_its_report_there(fmu_dir, tmp_path):
    r = fc.run("paper2_covert1", tmp_path / "covert1", fmus=fmu_dir, stop=92.0)
    report = (tmp_path / "covert1" / "report.md").read_text()
    assert r.ok and "| paper2_covert1 | leader | covert |" in report and "(figures/trajectories.png)" in report
    folder = tmp_path / "covert1"
    assert (folder / "report.html").is_file() and (folder / "figures" / "trajectories.png").is_file()
