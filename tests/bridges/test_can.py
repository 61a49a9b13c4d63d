"""CAN bridge over real python-can buses: the DBC, covert case 2 with F1's controller behind
CAN (virtual bus, udp_multicast in a network namespace, SocketCAN vcan0), a silent node, a
burst of malformed frames, record and replay, ODrive wheel drivers."""

import json
import math
import os
import shutil
import struct
import subprocess
import sys
import uuid
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from bridges.can import (
    BLOCK,
    OUT_OFF,
    CanNode,
    CanServer,
    control_frame,
    layout_for,
    open_bus,
    pack,
    unpack,
    write_dbc,
)
from bridges.common import BridgeProtocolError, BridgeTimeout, HostedComponent
from cosim_core.component import LocalFMU, describe_fmu
from fmus.build import MODELS
from orchestrator.model.scenario import load_scenario, resolve
from orchestrator.run.runner import component_plan, run_scenario
from tests.helpers import load_results

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "tests" / "bridges" / "can_scenario.py"


def channel():
    return f"test-{uuid.uuid4().hex[:8]}"  # buses of different tests never hear each other


def covert2(stop, remote=None):
    sc = load_scenario(resolve("paper2_covert2"))
    return sc.replace(run={"stop": stop}, remote=remote or {})


def serve_f1_ctrl(fmu_dir, interface, chan, stop):
    params, ins, outs = component_plan(covert2(stop), fmu_dir, "f1.ctrl")
    comp = LocalFMU("f1.ctrl", fmu_dir / "FollowerController.fmu")
    bus = open_bus(interface, chan)
    node = CanNode(HostedComponent("f1.ctrl", comp), layout_for(comp.variables, 0x100, ins, outs), bus,
                   parameters=params)
    return CanServer([node], bus), node


def can_spec(chan, **kw):
    return {"f1.ctrl": {"transport": "can", "interface": "virtual", "channel": chan, "signals": "used", **kw}}


@pytest.mark.parametrize("model", sorted(MODELS))
def test_dbc_from_model_description_reads_back_strict(fmu_dir, tmp_path, model):
    _, variables = describe_fmu(fmu_dir / f"{model}.fmu")
    lay = layout_for(variables, 0x200)
    path = write_dbc(lay, f"{model}_node", tmp_path / f"{model}.dbc")
    db = cantools.database.load_file(str(path), strict=True)
    rng = np.random.default_rng(1)
    specs = lay.inputs + lay.outputs
    for msg in db.messages:
        if "_in_" not in msg.name and "_out_" not in msg.name:
            continue
        j = int(msg.name.rsplit("_", 1)[1])
        group = lay.inputs if "_in_" in msg.name else lay.outputs
        values, raws = {}, []
        for k in (2 * j, 2 * j + 1):
            if k < len(group):
                s = group[k]
                raw = int(rng.integers(-int(s.limit / s.scale), int(s.limit / s.scale)))
                raws.append(raw)
                values[s.signal] = raw * s.scale
                sig = msg.get_signal_by_name(s.signal)
                assert sig.unit == (s.unit or None) and sig.scale == s.scale and sig.maximum == s.limit
                assert sig.comment == f"FMU variable {s.variable}"
        values[f"{msg.name}_counter"] = 17
        data = db.encode_message(msg.frame_id, values, strict=True)
        assert data == pack(raws[0], raws[1] if len(raws) > 1 else 0, 17)
        dec = db.decode_message(msg.frame_id, data)
        for name, v in values.items():
            assert dec[name] == pytest.approx(v, abs=1e-9)
    ids = [m.frame_id for m in db.messages]
    assert len(set(ids)) == len(ids) and all(0x200 <= i < 0x200 + BLOCK for i in ids)
    assert len(specs) == len([v for v in variables.values() if v.type == "Real" and v.causality in ("input", "output")])


def test_pack_unpack_signed_round_trip():
    for a, b, c in ((0, 0, 0), (-1, 1, 255), ((1 << 27) - 1, -(1 << 27), 3)):
        assert unpack(pack(a, b, c)) == (a, b, c)


def test_several_can_components_get_disjoint_ids(fmu_dir):
    from orchestrator.run.runner import make_components, scenario_system

    sc = covert2(1.0)
    system, _ = scenario_system(sc, fmu_dir)
    for comp in ("f1.ctrl", "f2.ctrl"):
        system.components[comp].remote = {"transport": "can", "interface": "virtual", "channel": channel()}
    comps = make_components(system)
    bases = [comps[c].base_id for c in ("f1.ctrl", "f2.ctrl")]  # the system description is not changed
    assert bases == [0x100, 0x180]
    for c in comps.values():
        c.terminate()


def test_covert2_with_f1_controller_on_virtual_bus_matches_local(fmu_dir, run_all, tmp_path):
    chan = channel()
    server, node = serve_f1_ctrl(fmu_dir, "virtual", chan, 150.0)
    try:
        oc = run_scenario(covert2(150.0, can_spec(chan)), tmp_path / "can", fmu_dir, make_figures=False)
    finally:
        server.close()
    cols, s_can, can_data = load_results(tmp_path / "can" / "results.csv")
    _, s_loc, loc_data = load_results(run_all / "paper2_covert2" / "results.csv")
    # within the DBC's quantization (1e-5 m, 1e-6 rad, 1e-6 m/s, 1e-5 N per frame) as the
    # closed loop carries it over 150 s
    for col, tol in (("f1.plant.pose.x", 2e-3), ("f1.plant.pose.y", 2e-3), ("f2.plant.pose.x", 2e-3),
                     ("f1.plant.sep.L", 2e-3), ("f1.ctrl.torque.tau_v", 1e-2), ("f1.ctrl.torque.tau_w", 1e-2),
                     ("leader.plant.pose.x", 0.0)):
        assert np.abs(s_can[col] - s_loc[col]).max() <= tol, col
    a = json.loads((tmp_path / "can" / "summary.json").read_text())["robots"]
    b = json.loads((run_all / "paper2_covert2" / "summary.json").read_text())["robots"]
    for r in a:
        assert a[r]["alarm_time"] == b[r]["alarm_time"] and a[r]["aux_alarm_time"] == b[r]["aux_alarm_time"]
        assert a[r]["heading_offset_end_deg"] == pytest.approx(b[r]["heading_offset_end_deg"], abs=0.05)
    st = oc.result.stats["remote"]["f1.ctrl"]
    # one reset, per step one exchange (evaluate at t, then step: every reader of the controller
    # sets its inputs from it after its stage), and the evaluation at t = 150
    assert st["malformed"] == st["stale"] == st["out_of_range"] == 0 and st["received"] == 1 + 15000 + 1


def test_silent_node_ends_run_within_two_steps(fmu_dir, tmp_path):
    chan = channel()
    server, _ = serve_f1_ctrl(fmu_dir, "virtual", chan, 20.0)

    def silence(k, n):
        if k == 500:
            server.close()

    with pytest.raises(BridgeTimeout) as info:
        run_scenario(covert2(20.0, can_spec(chan, timeout=0.2)), tmp_path / "s", fmu_dir, progress=silence,
                     make_figures=False)
    assert info.value.component == "f1.ctrl" and 5.0 <= info.value.time <= 5.02
    assert "no answer" in str(info.value) and "virtual" in str(info.value)
    _, s, _ = load_results(tmp_path / "s" / "results.csv")
    assert s["time"][-1] >= 4.95


def test_malformed_burst_counted_and_survived(fmu_dir, tmp_path):
    chan = channel()
    server, node = serve_f1_ctrl(fmu_dir, "virtual", chan, 6.0)
    rogue = can.Bus(interface="virtual", channel=chan)

    def burst(k, n):
        if k == 200:
            for _ in range(25):
                rogue.send(can.Message(arbitration_id=0x100 + OUT_OFF, data=b"\x01\x02\x03", is_extended_id=False))
                rogue.send(can.Message(arbitration_id=0x100 + 0x70, data=bytes(8), is_extended_id=False))
                rogue.send(can.Message(arbitration_id=0x100 + OUT_OFF + 1, data=pack((1 << 27) - 1, 0, 0),
                                       is_extended_id=False))
                rogue.send(can.Message(arbitration_id=0x100, data=b"\x00\x01", is_extended_id=False))

    try:
        dirty = run_scenario(covert2(6.0, can_spec(chan)), tmp_path / "d", fmu_dir, progress=burst,
                             make_figures=False)
        clean = run_scenario(covert2(6.0, can_spec(chan)), tmp_path / "c", fmu_dir, make_figures=False)
    finally:
        rogue.shutdown()
        server.close()
    assert np.array_equal(dirty.result.data, clean.result.data)
    st = dirty.result.stats["remote"]["f1.ctrl"]
    assert st["malformed"] >= 25 and st["unexpected_key"] >= 25 and st["out_of_range"] >= 25
    assert node.counters.malformed >= 25


def test_rogue_control_frame_is_refused_and_stops_the_run(fmu_dir, tmp_path):
    # one CONTROL frame with the reset command mid-run (it used to re-initialise the node and
    # change the results by up to 83): the node ignores it, the master sees a frame it did not
    # send on its CONTROL id and stops with one error; never "ok" with other numbers
    chan = channel()
    server, node = serve_f1_ctrl(fmu_dir, "virtual", chan, 6.0)
    rogue = can.Bus(interface="virtual", channel=chan)

    def reset(k, n):
        if k == 200:
            rogue.send(can.Message(arbitration_id=0x100 + 0x7E, data=control_frame(1, 0, 0, 0.0), is_extended_id=False))

    try:
        with pytest.raises(BridgeProtocolError, match="0x17e .* was not sent by this master") as info:
            run_scenario(covert2(6.0, can_spec(chan)), tmp_path / "r", fmu_dir, progress=reset, make_figures=False)
        assert node.counters.foreign == 1  # the reset was refused: the node was in a run
        meta = json.loads((tmp_path / "r" / "metadata.json").read_text())
        assert meta["status"] == "error" and "not sent by this master" in meta["error"]
        assert 2.0 <= info.value.time <= 2.1
        # the node is free again after the failed run ended it: a new run is served normally
        again = run_scenario(covert2(1.0, can_spec(chan)), tmp_path / "again", fmu_dir, make_figures=False)
        assert again.result.error is None
    finally:
        rogue.shutdown()
        server.close()


def test_rogue_answering_for_the_node_stops_the_run(fmu_dir, tmp_path):
    # from t = 2 s a rogue answers every CONTROL frame with made-up outputs and an ok STATUS,
    # racing the real node: the master sees two different answers to one exchange and stops
    chan = channel()
    server, node = serve_f1_ctrl(fmu_dir, "virtual", chan, 6.0)
    rogue = can.Bus(interface="virtual", channel=chan)
    n_out = layout_for(describe_fmu(fmu_dir / "FollowerController.fmu")[1], 0x100).out_frames()

    def impostor(msg):
        if msg.arbitration_id == 0x17E:
            command, counter, step, _ = struct.unpack("<BBIH", bytes(msg.data))
            for j in range(n_out):
                rogue.send(can.Message(arbitration_id=0x120 + j, data=pack(1234, -1234, counter), is_extended_id=False))
            rogue.send(can.Message(arbitration_id=0x17F, data=struct.pack("<BBIxx", 0, counter, step),
                                   is_extended_id=False))

    notifier = []

    def start(k, n):
        if k == 200 and not notifier:
            notifier.append(can.Notifier(rogue, [impostor]))

    try:
        with pytest.raises(BridgeProtocolError, match="two different answers on 0x1[2-7][0-9a-f] to exchange"):
            run_scenario(covert2(6.0, can_spec(chan)), tmp_path / "r", fmu_dir, progress=start, make_figures=False)
        meta = json.loads((tmp_path / "r" / "metadata.json").read_text())
        assert meta["status"] == "error" and "another participant answers for the node" in meta["error"]
    finally:
        for n in notifier:
            n.stop()
        rogue.shutdown()
        server.close()


@pytest.mark.parametrize("suffix", [".log", ".asc"])
def test_recorded_run_replayed_gives_same_results(fmu_dir, tmp_path, suffix):
    chan = channel()
    log = tmp_path / f"run{suffix}"
    server, _ = serve_f1_ctrl(fmu_dir, "virtual", chan, 5.0)
    try:
        live = run_scenario(covert2(5.0, can_spec(chan, record=str(log))), tmp_path / "live", fmu_dir,
                            make_figures=False)
    finally:
        server.close()
    assert log.stat().st_size > 10000
    replay = run_scenario(covert2(5.0, can_spec(chan, replay=str(log))), tmp_path / "replay", fmu_dir,
                          make_figures=False)
    assert np.array_equal(live.result.data, replay.result.data)
    assert replay.result.stats["remote"]["f1.ctrl"]["mismatched_tx"] == 0


def test_mcap_of_a_can_run_carries_the_bus_recording_frame_for_frame(fmu_dir, tmp_path):
    """``--format mcap`` with a ``record`` log: the frames python-can's reader finds in the log are
    those of the MCAP's ``/can/f1/ctrl`` channel, in order, both directions."""
    from mcap.reader import make_reader

    chan = channel()
    log = tmp_path / "run.log"
    server, _ = serve_f1_ctrl(fmu_dir, "virtual", chan, 2.0)
    try:
        sc = covert2(2.0, can_spec(chan, record=str(log))).replace(run={"format": "mcap"})
        run_scenario(sc, tmp_path / "m", fmu_dir, make_figures=False)
    finally:
        server.close()
    frames = list(can.LogReader(str(log)))
    with open(tmp_path / "m" / "results.mcap", "rb") as f:
        msgs = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/can/f1/ctrl"])]
    assert len(msgs) == len(frames) > 200
    assert [(m["arbitration_id"], bytes.fromhex(m["data"]), m["is_rx"]) for m in msgs] == \
        [(fr.arbitration_id, bytes(fr.data), bool(fr.is_rx)) for fr in frames]
    assert {m["is_rx"] for m in msgs} == {True, False}
    assert [m["timestamp"] for m in msgs] == sorted(m["timestamp"] for m in msgs) and msgs[0]["timestamp"] == 0

def _netns(name):
    if shutil.which("ip") is None or os.geteuid() != 0:
        pytest.skip("udp_multicast runs in a network namespace of its own: needs root and iproute2 (CI has both)")
    cmds = [["ip", "netns", "add", name], ["ip", "netns", "exec", name, "ip", "link", "set", "lo", "up"],
            ["ip", "netns", "exec", name, "ip", "link", "set", "lo", "multicast", "on"],
            ["ip", "netns", "exec", name, "ip", "route", "add", "224.0.0.0/4", "dev", "lo"]]
    for c in cmds:
        subprocess.run(c, check=True, capture_output=True)


def _result_line(proc):
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert lines, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads(lines[-1])


def test_covert2_over_udp_multicast_in_network_namespace(fmu_dir, tmp_path):
    ns = f"fc{uuid.uuid4().hex[:6]}"
    _netns(ns)
    try:
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        proc = subprocess.run(["ip", "netns", "exec", ns, sys.executable, str(SCRIPT), "--interface", "udp_multicast",
                               "--channel", "239.74.163.2", "--stop", "85", "--out", str(tmp_path), "--fmus",
                               str(fmu_dir)], capture_output=True, text=True, timeout=900, env=env, cwd=ROOT)
    finally:
        subprocess.run(["ip", "netns", "del", ns], capture_output=True)
    out = _result_line(proc)
    assert proc.returncode == 0 and out["ok"], out
    assert out["detection"]["can"]["f1"][1] is not None  # the aux detector fired over this bus too
    assert out["stats"]["stale"] == out["stats"]["malformed"] == 0


def _host_has_vcan():
    return Path("/sys/class/net/vcan0").exists()


@pytest.mark.vm
def test_covert2_over_socketcan_vcan0(fmu_dir, tmp_path):
    """Real SocketCAN: vcan0 here if the kernel has it (the full 150 s), else inside the VM of
    tests/vm (docs/vcan.md; 2 s, the guest runs ~10x slower under TCG)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    args = [str(SCRIPT), "--interface", "socketcan", "--channel", "vcan0", "--out", str(tmp_path), "--fmus",
            str(fmu_dir)]
    if _host_has_vcan():
        proc = subprocess.run([sys.executable, *args, "--stop", "150"], capture_output=True, text=True, timeout=900,
                              env=env, cwd=ROOT)
    else:
        if not shutil.which("qemu-system-x86_64") and not os.environ.get("CI"):
            pytest.skip("no vcan0 and no QEMU: run tests/vm/prepare.sh (CI does)")
        cmd = " ".join([sys.executable, *args, "--stop", "2", "--timeout", "5"])
        proc = subprocess.run(["bash", str(ROOT / "tests" / "vm" / "run.sh"), "1200", cmd], capture_output=True,
                              text=True, timeout=1500, env=env, cwd=ROOT)
    out = _result_line(proc)
    assert proc.returncode == 0 and out["ok"], out
    assert out["interface"] == "socketcan" and out["stats"]["received"] > 0
    assert math.isfinite(out["max_abs_diff"]["pose.x"])


def test_dbc_command_writes_the_used_layout(fmu_dir, tmp_path, capsys):
    from orchestrator.cli import main

    out = tmp_path / "f1_ctrl.dbc"
    assert main(["dbc", "paper2_covert2", "f1.ctrl", "--out", str(out), "--signals", "used", "--fmus",
                 str(fmu_dir)]) == 0
    assert "5 input frames" in capsys.readouterr().out
    db = cantools.database.load_file(str(out), strict=True)
    names = {m.name for m in db.messages}
    assert {"f1_ctrl_in_0", "f1_ctrl_out_0", "f1_ctrl_control", "f1_ctrl_status"} <= names
    y_l = db.get_message_by_name("f1_ctrl_in_0").get_signal_by_name("y_L")
    assert (y_l.scale, y_l.unit, y_l.minimum, y_l.maximum) == (1e-5, "m", -1000.0, 1000.0)
    assert main(["dbc", "paper2_covert2", "f9.ctrl", "--out", str(out), "--fmus", str(fmu_dir)]) == 2


def test_dbc_has_unique_signal_names_cycle_times_and_converts_to_arxml(fmu_dir, tmp_path):
    """Signal names unique across the database, the nodes named, free-running frames with the
    node's period; canmatrix converts the DBC to AUTOSAR ARXML, which cantools reads back with
    every message and signal (name, id, bit position, scaling). Before the names were unique,
    the ARXML of a DBC with a counter_0 in two messages was refused by cantools."""
    from bridges.can.dbc import dbc_to_arxml
    from orchestrator.cli import main

    out = tmp_path / "f1_ctrl.dbc"
    assert main(["dbc", "paper2_covert2", "f1.ctrl", "--out", str(out), "--rate", "100", "--fmus",
                 str(fmu_dir)]) == 0
    db = cantools.database.load_file(str(out), strict=True)
    names = [s.name for m in db.messages for s in m.signals]
    assert len(names) == len(set(names)), sorted(n for n in names if names.count(n) > 1)
    assert {n.name for n in db.nodes} == {"master", "f1_ctrl"}
    data = [m for m in db.messages if "_in_" in m.name or "_out_" in m.name]
    assert data and all(m.cycle_time == 10 for m in data)
    assert db.get_message_by_name("f1_ctrl_control").cycle_time is None  # lockstep commands: on event
    arxml = tmp_path / "f1_ctrl.arxml"
    dbc_to_arxml(out, arxml)  # canmatrix, then what it loses written back (bridges/can/dbc.py)
    back = cantools.database.load_file(str(arxml), strict=True)
    # canmatrix names an ARXML frame FRAME_<message>
    assert {m.name.removeprefix("FRAME_") for m in back.messages} == {m.name for m in db.messages}
    for m in db.messages:
        b = back.get_message_by_name(f"FRAME_{m.name}")
        assert b.frame_id == m.frame_id and b.length == m.length
        for s in m.signals:
            t = b.get_signal_by_name(s.name)
            assert (t.start, t.length, t.is_signed, t.scale, t.offset) == (s.start, s.length, s.is_signed, s.scale,
                                                                           s.offset), (m.name, s.name)
