"""Node ids and error codes, per protocol: ODrive (CANSimple) 0-63, CANopen 1-127 (0 is the
NMT broadcast), the two wheels different, an 11-bit id used by two components of one bus
refused; axis-error bits that the DBC does not name kept in the message."""

import uuid

import pytest

from bridges.common import BridgeError
from bridges.odrive.cansimple import CanSimple
from cosim_core.errors import ScenarioError
from cosim_core.transports import parse_options
from orchestrator.model.formation import leader_pair_system
from orchestrator.run.runner import make_components


@pytest.mark.parametrize("transport,ids,ok", [
    ("odrive", [0, 63], True), ("odrive", [0, 64], False), ("odrive", [5, 5], False),
    ("cia402", [1, 127], True), ("cia402", [0, 1], False), ("cia402", [64, 100], True), ("cia402", [2, 2], False),
    ("cia402", [2, 128], False),
])
def test_node_ids_are_checked_per_protocol(transport, ids, ok):
    table = {"transport": transport, "node_ids": ids}
    if ok:
        assert parse_options(table, "scenario.toml: remote 'leader.plant'")[1].node_ids == tuple(ids)
    else:
        with pytest.raises(ScenarioError, match="scenario.toml: remote 'leader.plant'"):
            parse_options(table, "scenario.toml: remote 'leader.plant'")


def _system(fmu_dir, remotes):
    s = leader_pair_system(fmu_dir, {}, {"init.theta_R": 0.0})
    for name, remote in remotes.items():
        s.components[name].remote = remote
    return s


def test_an_id_used_twice_on_one_bus_is_refused_in_one_line(fmu_dir):
    chan = f"ids-{uuid.uuid4().hex[:8]}"
    # ODrive node 8 uses ids 0x100-0x11f: the CAN component's block at 0x100 overlaps it
    s = _system(fmu_dir, {"plant": {"transport": "odrive", "interface": "virtual", "channel": chan,
                                    "node_ids": [8, 9]},
                          "ctrl": {"transport": "can", "interface": "virtual", "channel": chan, "base_id": 0x100}})
    with pytest.raises(BridgeError) as info:
        make_components(s)
    msg = str(info.value)
    assert "0x100" in msg and f"virtual:{chan}" in msg and "'plant'" in msg and "'ctrl'" in msg, msg
    assert "\n" not in msg
    # on another bus, or in another block, the same ids are fine; and the claim ends with the run
    for ctrl in ({"transport": "can", "interface": "virtual", "channel": chan + "b", "base_id": 0x100},
                 {"transport": "can", "interface": "virtual", "channel": chan, "base_id": 0x180}):
        comps = make_components(_system(fmu_dir, {"plant": s.components["plant"].remote, "ctrl": ctrl}))
        for c in comps.values():
            c.terminate()


def test_axis_error_bits_the_dbc_does_not_name_stay_in_the_message():
    codec = CanSimple("0.6.10")
    assert codec.error_names(0x20) == "0x20 (DRV_FAULT)"
    both = codec.error_names(0x20 | 0x20000000)
    assert both.startswith("0x20000020 (") and "DRV_FAULT" in both and "unnamed bits 0x20000000" in both, both
    assert codec.error_names(0) == "NONE"
