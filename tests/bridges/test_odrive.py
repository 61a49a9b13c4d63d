"""The leader's plant on two ODrives over CAN: the driver against a simulated pair that
behaves like the firmware (boots IDLE, ignores torque outside closed loop, reports errors in
its heartbeat; bridges/odrive/sim.py), every frame through ODrive's own DBC."""

import json
import signal
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest

from bridges.odrive.cansimple import CLOSED_LOOP, IDLE, SET_AXIS_STATE, SET_INPUT_TORQUE, CanSimple
from tests.bridges.odrive_run import run
from tests.helpers import wait_line

HERE = Path(__file__).parent


@pytest.fixture(scope="module")
def all_fmu(fmu_dir):
    res, _, _ = run(fmu_dir, 60.0, firmware=None)
    assert res.error is None
    return res


def frames(log):
    return [m for m in can.LogReader(str(log)) if not m.is_error_frame]


def last_commands(log, codec):
    """node -> {command: signals} of the last frames the driver sent."""
    out = {}
    for m in frames(log):
        if not m.is_rx:
            node, name, sig = codec.decode(m)
            out.setdefault(node, {})[name] = sig
    return out


@pytest.mark.parametrize("firmware,encoder,gear,direction", [("0.6.10", "cyclic", 1.0, (1, 1)),
                                                             ("0.5.6", "request", 1.0, (1, 1)),
                                                             ("0.6.10", "cyclic", 12.5, (1, -1))])
def test_odrive_run_tracks_like_all_fmu_and_every_frame_decodes_with_odrives_dbc(
        fmu_dir, tmp_path, all_fmu, firmware, encoder, gear, direction):
    log = tmp_path / "run.log"
    res, sim, _ = run(fmu_dir, 60.0, log, firmware=firmware, encoder=encoder, gear_ratio=gear, direction=direction)
    assert res.error is None, res.error
    # float32 torques and encoder velocities and the pose integrated from the wheel speeds:
    # within 0.1 mm of the all-FMU run, tracking error within 1e-5
    assert np.abs(res.data[:, 1:3] - all_fmu.data[:, 1:3]).max() < 1e-4
    assert np.abs(res.data[:, 3] - all_fmu.data[:, 3]).max() < 1e-5
    # strict decoding (length and layout) of every frame, both directions, with that firmware's DBC
    codec = CanSimple(firmware)
    decoded = [codec.decode(m)[1] for m in frames(log)]
    assert len(decoded) > 4 * 6000 and sim.rejected == 0
    assert decoded.count(SET_INPUT_TORQUE) == 2 * 6000 + 4  # 2 per step, 2 at start-up, 2 at the end
    assert decoded.count("Get_Encoder_Estimates") == (4 if encoder == "request" else 2) * 6000
    end = last_commands(log, codec)
    assert all(end[n][SET_INPUT_TORQUE]["Input_Torque"] == 0.0 for n in (0, 1))
    assert all(end[n][SET_AXIS_STATE]["Axis_Requested_State"] == IDLE for n in (0, 1))
    assert all(a.state == IDLE and a.torque == 0.0 for a in sim.axes.values())


def test_a_drive_left_idle_stops_the_run_at_start_up(fmu_dir, tmp_path):
    log = tmp_path / "run.log"
    err, sim, _ = run(fmu_dir, 10.0, log, stuck_idle=1)
    assert isinstance(err, Exception)
    assert "ODrive node 1 (left wheel)" in str(err) and "state IDLE" in str(err)
    assert "not in CLOSED_LOOP_CONTROL" in str(err) and "option timeout" in str(err)
    assert all(a.state == IDLE and a.torque == 0.0 for a in sim.axes.values())
    assert len(sim.applied) <= 1  # at most the final zero-torque step: the robot never moved
    assert max(abs(t) for _, *ts in sim.applied for t in ts) == 0.0


def test_a_drive_fault_stops_the_run_within_two_steps(fmu_dir, tmp_path):
    log = tmp_path / "run.log"
    res, sim, _ = run(fmu_dir, 10.0, log, fault_at=3.0, fault_node=1)
    err = res.error
    assert err is not None and "ODrive node 1 (left wheel)" in str(err) and "DRV_FAULT" in str(err)
    assert 3.0 - 1e-9 <= err.time <= 3.02 + 1e-9, err.time
    assert res.time[-1] <= 3.02 + 1e-9  # what was computed up to the fault is kept
    end = last_commands(log, CanSimple())
    assert all(end[n][SET_INPUT_TORQUE]["Input_Torque"] == 0.0 for n in (0, 1))
    assert all(end[n][SET_AXIS_STATE]["Axis_Requested_State"] == IDLE for n in (0, 1))
    assert all(a.state == IDLE and a.torque == 0.0 for a in sim.axes.values())
    assert sim.applied[-1][1:] == (0.0, 0.0)


def test_ctrl_c_mid_run_leaves_both_axes_idle_with_zero_torque(fmu_dir, tmp_path):
    log = tmp_path / "run.log"
    p = subprocess.Popen([sys.executable, str(HERE / "odrive_run.py"), "--stop", "3600", "--record", str(log),
                          "--fmus", str(fmu_dir)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:  # mid-run: 100 steps done (the run's own progress line), whatever the machine's speed
        output = wait_line(p, lambda ln: ln.startswith("STEP ") and int(ln.split()[1]) >= 100, 300,
                           "the ODrive run's 100th step")
        assert output.lines[0].startswith("RUNNING"), output.lines
        p.send_signal(signal.SIGINT)
        err = p.stderr.read()
        out = output.all()
    finally:
        p.kill()
    assert p.returncode == 0, err[-2000:]
    got = json.loads(out.strip().splitlines()[-1])
    assert got["error"] and "stopped by" in got["error"], got
    assert got["steps"] > 50 and all(s == IDLE for s in got["states"].values())
    assert all(t == 0.0 for t in got["torques"].values())
    end = last_commands(log, CanSimple())
    assert all(end[n][SET_INPUT_TORQUE]["Input_Torque"] == 0.0 for n in (0, 1))
    assert all(end[n][SET_AXIS_STATE]["Axis_Requested_State"] == IDLE for n in (0, 1))
    # the drives were in closed loop during the run (the recording's heartbeats say so)
    states = [CanSimple().decode(m)[2]["Axis_State"] for m in frames(log)
              if m.is_rx and CanSimple().decode(m)[1] == "Heartbeat"]
    assert states.count(CLOSED_LOOP) > 50


def test_torque_limit_saturates_and_replay_reproduces_the_run(fmu_dir, tmp_path, all_fmu):
    log = tmp_path / "run.log"
    res, _, m = run(fmu_dir, 20.0, log, torque_limit=0.05)
    assert res.error is None
    sat = res.stats["remote"]["plant"]["saturated"]
    assert sat > 100  # the start transient asks for more than 0.05 N m
    k = len(res.time)
    assert np.abs(res.data[:, 1:3] - all_fmu.data[:k, 1:3]).max() > 1e-3  # and it tracks differently
    # the recorded frames replayed instead of the drives: the same run bit for bit, and the
    # driver sent what it sent then
    again, sim, _ = run(fmu_dir, 20.0, replay=log, torque_limit=0.05)
    assert sim is None and again.error is None
    assert np.array_equal(again.data, res.data)
    assert again.stats["remote"]["plant"]["mismatched_tx"] == 0
