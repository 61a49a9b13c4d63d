"""Real drives on their own clock (scripts/drives.py, short version): the leader's wheels on
free-running simulated ODrives and CiA 402 drives, each pair its own process on python-can
udp_multicast in a network namespace, the master `formation run` paced to the wall clock.

- fresh feedback (ODrive estimates every 2 ms, the rate docs/how-to/real-drives.md asks for): the FDI scenario
  (paper1_case1) and the covert one (paper2_covert1), attacks
  moved to t = 11 s, 14 s runs: the sample age stays under two loop periods (p99), no alarm
  before onset (the residual floor under half the threshold), the FDI alarm and the covert
  attack's aux alarm within 0.1 s of onset, tracking close to the all-FMU run;
- master loss: SIGKILL mid-run; both drive types at zero torque within the configured timeout
  (0.2 s), measured on a bus recording made by python-can's logger in another process;
- faults: a drive that falls silent and a bus-off each stop the run with one line naming it.

The full version (150 s, attacks at 90 s, estimates at 10 ms, 2 ms and on request) is the
script's default; its figures are in docs/reference/benchmarks.md."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from scripts.netns import available

ROOT = Path(__file__).resolve().parents[2]
H_MS = 10.0  # the scenarios' loop period [ms]


@pytest.fixture(scope="module")
def rows(fmu_dir):
    if not available():
        pytest.skip("udp_multicast between processes runs in a network namespace: needs root and iproute2")
    if int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) > 1:  # realtime: not beside other tests' load
        pytest.skip("realtime drives run alone: python -m pytest tests/bridges/test_drives.py (.ci/run does)")
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "drives.py"), "--stop", "14", "--onset", "11",
                           "--rates", "2", "--drives", "odrive,cia402", "--fmus", str(fmu_dir)],
                          capture_output=True, text=True, timeout=1800, cwd=ROOT)
    out = [json.loads(ln) for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert out and "cases" in out[-1], proc.stdout[-3000:] + proc.stderr[-3000:]
    return out[:-1]


@pytest.mark.parametrize("drive", ["odrive", "cia402"])
@pytest.mark.parametrize("scenario", ["paper1_case1", "paper2_covert1"])
def test_free_running_drives_give_fresh_feedback_and_the_detectors_still_work(rows, drive, scenario):
    r = next(x for x in rows if x["case"] == "fresh" and x["drive"] == drive and x["scenario"] == scenario)
    assert r["exit"] == 0 and r["error"] is None, r
    for side in ("age_ms_right", "age_ms_left"):  # the newest sample, drained queue: under two loop periods
        assert r["ages_ms"][side]["p99"] < 2 * H_MS, r
    # the wheels on their own clock: the leader's pose within 5 cm of the all-FMU run
    assert r["leader_pose_dev_vs_all_fmu_m"] < 0.05, r


@pytest.mark.parametrize("drive", ["odrive", "cia402"])
@pytest.mark.parametrize("scenario", ["paper1_case1", "paper2_covert1"])
def test_free_running_drives_raise_no_false_alarm_and_both_detectors_fire_at_onset(rows, drive, scenario):
    r = next(x for x in rows if x["case"] == "fresh" and x["drive"] == drive and x["scenario"] == scenario)
    # the feedback read at the end of each step (sample_at = "end"): the attack-free residual
    # floor stays under half the 0.01 threshold (all FMUs: ~1e-6; read at the step's start,
    # a step late, it was ~5e-3 with alarms before onset)
    assert not r["false_alarms"] and r["residual_floor_before_onset"] < 5e-3, r
    assert r["alarm_delay_s"] is not None and r["alarm_delay_s"] <= 0.1 + 1e-9, r  # covert: the aux alarm


@pytest.mark.parametrize("drive", ["odrive", "cia402"])
def test_a_killed_master_leaves_both_drives_at_zero_torque_within_the_timeout(rows, drive):
    r = next(x for x in rows if x["case"] == "loss" and x["drive"] == drive)
    assert r["master_running_when_killed"], r
    assert len(r["zero_torque_after_s"]) == 2, r
    assert all(r["limit_s"] - 0.005 <= v <= r["limit_s"] + 0.02 for v in r["zero_torque_after_s"].values()), r


@pytest.mark.parametrize("drive", ["odrive", "cia402"])
@pytest.mark.parametrize("kind", ["silent", "bus-off"])
def test_a_silent_drive_and_a_bus_off_stop_the_run_in_one_line_with_results_kept(rows, drive, kind):
    r = next(x for x in rows if x["case"] == "fault" and x["drive"] == drive and x["fault"] == kind)
    assert r["ok"], r
