"""The ODrive transport against odrive-can's own mock ODrive (third-party, unmodified:
``odrive_can.mock.ODriveCANMock``, one per axis, each in a thread of its own on a python-can
virtual bus). What the mock does, from its source: heartbeats every 0.2 s, encoder estimates
every 0.1 s, a state change 0.5 s after Set_Axis_State, and it ignores Set_Input_Torque (in
torque control it reports zero velocity). So the test checks the sequence and the frames, not
tracking; the plausibility check must notice that the wheels never move."""

import asyncio
import logging
import threading
import time
import uuid

import can
import pytest

odrive_mock = pytest.importorskip("odrive_can.mock")

from bridges.odrive import ODriveWheels  # noqa: E402
from bridges.odrive.cansimple import CLOSED_LOOP, IDLE, SET_AXIS_STATE, SET_INPUT_TORQUE, CanSimple  # noqa: E402
from cosim_core.component import LocalFMU  # noqa: E402
from cosim_core.master import Master  # noqa: E402
from orchestrator.model.formation import leader_pair_system  # noqa: E402


def serve(mock):
    """The mock's own asyncio main, in a thread, until the loop is stopped."""
    loop = asyncio.new_event_loop()
    task = loop.create_task(mock.main())
    th = threading.Thread(target=lambda: loop.run_until_complete(asyncio.wait([task])), daemon=True)
    th.start()
    return loop, task, th


def test_odrive_cans_mock_reaches_closed_loop_runs_and_ends_idle(fmu_dir, tmp_path, caplog):
    chan = f"mock-{uuid.uuid4().hex[:8]}"
    mocks = [odrive_mock.ODriveCANMock(axis, can.Bus(interface="virtual", channel=chan)) for axis in (0, 1)]
    loops = [serve(m) for m in mocks]
    log = tmp_path / "mock.log"
    s = leader_pair_system(fmu_dir, {}, {"init.theta_R": 0.0})
    # the mock's rates: heartbeat 200 ms, estimates 100 ms; its state change takes 0.5 s; it
    # has no endpoint access (no watchdog to set)
    s.components["plant"].remote = {"transport": "odrive", "interface": "virtual", "channel": chan, "timeout": 1.5,
                                    "heartbeat_rate_ms": 200, "max_age": 0.25, "watchdog_timeout": 0.0,
                                    "stall_time": 1.0, "record": str(log)}
    comps = {n: LocalFMU(n, c.source) for n, c in s.components.items()}
    comps["plant"] = ODriveWheels("plant", s.components["plant"])
    m = Master(s, comps, 0.01, 0.0, 3.0, record=[("plant", "pose.x"), ("plant", "drive.age_r")], realtime=1.0)
    try:
        with caplog.at_level(logging.WARNING, logger="bridges"):
            m.setup()
            assert all(str(mk.odrive.axis_state) == "CLOSED_LOOP_CONTROL" for mk in mocks)
            res = m.run()
    finally:
        m.terminate()
    time.sleep(1.5)  # the mock takes 0.5 s per state change, after the IDLE request
    states = [str(mk.odrive.axis_state) for mk in mocks]
    for loop, task, th in loops:
        loop.call_soon_threadsafe(task.cancel)
        th.join(timeout=5)
    assert res.error is None, res.error
    assert states == ["IDLE", "IDLE"]
    # the mock ignores torque: the wheels never moved, and the transport said so, naming a drive
    assert abs(res.column("plant.pose.x")).max() == 0.0
    stalls = [r.getMessage() for r in caplog.records if "did not move" in r.getMessage()]
    assert stalls and "ODrive node 0 (right wheel)" in stalls[0], [r.getMessage() for r in caplog.records]
    # every frame, both directions, decodes strictly with ODrive's DBC; the driver's sequence
    codec = CanSimple()
    frames = [mm for mm in can.LogReader(str(log)) if not mm.is_error_frame]
    decoded = [(mm.is_rx, *codec.decode(mm)) for mm in frames]
    sent = [(node, name, sig) for rx, node, name, sig in decoded if not rx]
    assert [sig["Axis_Requested_State"] for node, name, sig in sent if name == SET_AXIS_STATE] == \
        [CLOSED_LOOP, CLOSED_LOOP, IDLE, IDLE]
    torques = [sig["Input_Torque"] for node, name, sig in sent if name == SET_INPUT_TORQUE]
    assert len(torques) >= 2 * 300 and torques[-2:] == [0.0, 0.0] and max(map(abs, torques)) > 0.05
    got = {name for rx, node, name, sig in decoded if rx}
    assert {"Heartbeat", "Get_Encoder_Estimates"} <= got
    # estimates every 100 ms: the age column stays within that, and over two loop periods it
    # was counted as stale without stopping the run (max_age 0.25 s)
    ages = res.column("plant.drive.age_r")
    assert 0.0 <= ages.min() and ages.max() < 0.25
