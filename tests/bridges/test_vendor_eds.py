"""CiA 402 drives as vendors ship them: drives described by real vendors' EDS files
(bridges/cia402/vendor/, origin and license in SOURCES.md), each simulated on
canopen.LocalNode from that file. The transport reads 6502 before 6060; neither drive has a
torque mode (the maxon EPOS 70/10 has no target torque object at all), so start-up stops with
one line naming the node and what is missing: the modes it has, or the object. A drive
without 6076 or 608F in its EDS runs with the values given as options, and is refused in one
line naming the object without them."""

import time
import uuid
from pathlib import Path

import can
import pytest

from bridges.cia402 import CiA402Wheels, SimulatedCiA402Pair
from cosim_core.component import LocalFMU
from cosim_core.master import Master
from orchestrator.model.formation import leader_pair_system

VENDOR = Path(__file__).resolve().parents[2] / "bridges" / "cia402" / "vendor"
SHIPPED = VENDOR.parent / "drive.eds"


def start(fmu_dir, eds, stop=1.0, sim_kw=None, **remote):
    """(result or the start-up error, the simulated pair, the plant)."""
    s = leader_pair_system(fmu_dir, {}, {"init.theta_R": 0.0})
    chan = f"eds-{uuid.uuid4().hex[:8]}"
    sim = SimulatedCiA402Pair(can.Bus(interface="virtual", channel=chan), eds=eds, clock="lockstep", **(sim_kw or {}))
    s.components["plant"].remote = {"transport": "cia402", "interface": "virtual", "channel": chan, "eds": str(eds),
                                    "lockstep": True, **remote}
    comps = {n: LocalFMU(n, c.source) for n, c in s.components.items()}
    comps["plant"] = plant = CiA402Wheels("plant", s.components["plant"])
    m = Master(s, comps, 0.01, 0.0, stop, record=[("plant", "pose.x")])
    try:
        try:
            m.setup()
        except Exception as exc:
            return exc, sim, plant
        return m.run(), sim, plant
    finally:
        m.terminate()
        time.sleep(0.05)
        sim.close()


@pytest.mark.parametrize("eds,modes", [
    ("maxon_epos_70_10.eds", None),  # no 6071 (target torque) at all, and a 6502 without a value
    ("technosoft_ipos.eds", "profile position (1), profile velocity (3), homing (6), interpolated position (7)")])
def test_a_vendor_drive_without_a_torque_mode_is_refused_in_one_line(fmu_dir, eds, modes):
    err, sim, _ = start(fmu_dir, VENDOR / eds)
    assert isinstance(err, Exception) and "\n" not in str(err)
    assert "CiA 402 node 2 (right wheel)" in str(err), err
    if modes:
        assert "no torque mode" in str(err) and modes in str(err), err
    else:  # refused before anything is written: the object that is missing, named
        assert "no 6071h (target torque) in its EDS" in str(err), err
    # nothing was enabled: both drives still switched-on-disabled, no torque applied
    assert all(d.state == "SWITCH ON DISABLED" for d in sim.drives.values())
    assert not sim.applied or max(abs(x) for _, *ts in sim.applied for x in ts) == 0.0


def without(tmp_path, index: str) -> Path:
    """The shipped EDS with one object removed (a drive that does not have it)."""
    text, out, skip = SHIPPED.read_text().splitlines(), [], False
    for ln in text:
        if ln.startswith("["):
            skip = ln.strip("[]").upper().startswith(index.upper())
        if not skip and ln.strip().upper() != f"=0X{index.upper()}" and not ln.upper().endswith(f"=0X{index.upper()}"):
            out.append(ln)
    p = tmp_path / f"no_{index}.eds"
    p.write_text("\n".join(out) + "\n")
    return p


@pytest.mark.parametrize("index,option,value", [("6076", "rated_torque", 1.0), ("608F", "encoder_resolution", 4096)])
def test_a_missing_unit_object_comes_from_an_option_or_is_refused_naming_it(fmu_dir, tmp_path, index, option, value):
    eds = without(tmp_path, index)
    err, _, _ = start(fmu_dir, eds)
    assert isinstance(err, Exception) and f"no {index}h" in str(err) and f"option {option}" in str(err), err
    # the drive's own value (the sim's: 1 N m rated, 4096 increments per revolution) given
    res, sim, plant = start(fmu_dir, eds, stop=2.0, **{option: value})
    assert res.error is None, res.error
    assert abs(res.column("plant.pose.x")).max() > 1e-3  # the robot moved: torque applied, speed read
    mapped = [v.od.index for v in plant.drives[2].tpdo[1].map]
    assert mapped[:2] == [0x6041, 0x606C]  # the mapping written and read back, by index
