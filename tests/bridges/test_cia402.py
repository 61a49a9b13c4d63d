"""The leader's plant on two CiA 402 drives over CANopen (the canopen library, the shipped
EDS): the driver against simulated drives on canopen's LocalNode (SDO server, NMT, PDOs from
the EDS, the CiA 402 state machine; bridges/cia402/sim.py)."""

import time
import uuid

import can
import numpy as np
import pytest

from bridges.cia402 import CiA402Wheels, SimulatedCiA402Pair
from bridges.cia402.states import SWITCH_ON_DISABLED
from cosim_core.component import LocalFMU
from cosim_core.master import Master
from orchestrator.model.formation import leader_pair_system

X0 = (-0.3, 0.2, 0.05, 0.0, 0.0)
REC = [("plant", "pose.x"), ("plant", "pose.y"), ("ctrl", "track.e_norm")]


def run(fmu_dir, stop, drives=True, **sim_kw):
    """(result or the setup error, the simulated pair or None)."""
    s = leader_pair_system(fmu_dir, dict(zip(("init.x", "init.y", "init.theta"), X0)), {"init.theta_R": 0.0})
    comps = {n: LocalFMU(n, c.source) for n, c in s.components.items()}
    sim = None
    if drives:
        chan = f"cia402-{uuid.uuid4().hex[:8]}"
        sim = SimulatedCiA402Pair(can.Bus(interface="virtual", channel=chan), x0=X0, clock="lockstep", **sim_kw)
        s.components["plant"].remote = {"transport": "cia402", "interface": "virtual", "channel": chan,
                                        "lockstep": True}
        comps["plant"] = CiA402Wheels("plant", s.components["plant"])
    m = Master(s, comps, 0.01, 0.0, stop, record=REC)
    try:
        try:
            m.setup()
        except Exception as exc:
            return exc, sim
        return m.run(), sim
    finally:
        m.terminate()
        if sim:
            time.sleep(0.05)  # the last SDO answers are in
            sim.close()


@pytest.fixture(scope="module")
def all_fmu(fmu_dir):
    res, _ = run(fmu_dir, 60.0, drives=False)
    assert res.error is None
    return res


def test_leader_on_cia402_drives_tracks_like_all_fmu(fmu_dir, all_fmu):
    res, sim = run(fmu_dir, 60.0)
    assert res.error is None, res.error
    # target torque in per mille of the rated torque (60 mN m: 6e-5 N m) and the velocity in
    # 2^20 increments per revolution: within 0.1 mm of the all-FMU run over 60 s
    assert np.abs(res.data[:, 1:3] - all_fmu.data[:, 1:3]).max() < 1e-4
    assert np.abs(res.data[:, 3] - all_fmu.data[:, 3]).max() < 1e-4
    st = res.stats["remote"]["plant"]
    assert st["sent"] == st["received"] == 2 * 6000 and sim.steps == 6000
    # the end: both drives back to Switch On Disabled, no torque, NMT pre-operational
    for d in sim.drives.values():
        assert d.state == SWITCH_ON_DISABLED and d.torque_pm == 0 and d.node.nmt.state == "PRE-OPERATIONAL"


def test_a_cia402_fault_stops_the_run_within_two_steps(fmu_dir):
    res, sim = run(fmu_dir, 10.0, fault_at=3.0, fault_node=3)
    err = res.error
    assert err is not None and "CiA 402 node 3 (left wheel)" in str(err)
    assert "FAULT" in str(err) and "error code 0x2310" in str(err)
    assert 3.0 - 1e-9 <= err.time <= 3.02 + 1e-9, err.time
    assert sim.applied[-1][1:] == (0.0, 0.0) or sim.applied[-1][0] <= 3.02
    for d in sim.drives.values():  # the faulted drive reset and disabled, the other disabled
        assert d.state == SWITCH_ON_DISABLED and d.torque_pm == 0


def test_a_drive_that_never_enables_stops_the_run_at_start_up(fmu_dir):
    err, sim = run(fmu_dir, 10.0, stuck=2)
    assert isinstance(err, Exception)
    assert "CiA 402 node 2 (right wheel)" in str(err) and "not READY TO SWITCH ON" in str(err)
    assert sim.steps == 0 and all(d.torque_pm == 0 for d in sim.drives.values())
