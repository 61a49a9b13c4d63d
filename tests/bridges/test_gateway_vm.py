"""Two machines: the rig is the VM of tests/vm (its own kernel, a real vcan0), with F1's
controller-observer as a CAN node and the gateway, each its own process
(tests/bridges/gateway_rig.py); the master runs here and reaches the gateway over TCP
through the VM's network (QEMU's user network, a forwarded port).

Under TCG the VM runs ~10x slower than this machine: an exchange takes ~30 ms, so CI runs
covert case 2 to ``FORMATION_RIG_STOP`` (default 10 s, 1,000 steps); the attack part needs
``FORMATION_RIG_STOP=85`` (8,500 steps, ~5 min)."""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest

from bridges.auth import write_key
from bridges.common import BridgeTimeout
from orchestrator.run.runner import run_scenario
from tests.bridges.gateway_rig import KILL_DATA, STOP_DATA, STOP_ID
from tests.bridges.test_can import channel, covert2, serve_f1_ctrl
from tests.bridges.test_gateway import zenoh_spec
from tests.helpers import free_port, interrupt, load_results, settled

ROOT = Path(__file__).resolve().parents[2]
STOP = float(os.environ.get("FORMATION_RIG_STOP", "10"))
START_TIMEOUT = 300.0  # [s] the rig's node under emulation on a slow machine


def _wait(what, cond, limit, vm):
    """Poll ``cond`` (an observable state) until it holds; fail naming ``what`` after ``limit`` s."""
    t0 = time.monotonic()
    while not cond():
        if vm.poll() is not None:
            pytest.fail(f"the VM ended before {what}: {vm.communicate()[0][-3000:]}")
        if time.monotonic() - t0 > limit:
            pytest.fail(f"no {what} within {limit} s")
        time.sleep(0.05)
    return time.monotonic() - t0


def _after_heartbeats(bus, n, vm):
    """Wait for ``n`` more heartbeats of the gateway (each carries its counters)."""
    for _ in range(n):
        seen = bus.last_alive
        _wait("a heartbeat of the rig's gateway", lambda seen=seen: bus.last_alive != seen, 30, vm)


@pytest.mark.vm
def test_master_here_rig_in_the_vm_over_the_gateway(fmu_dir, tmp_path):
    if not shutil.which("qemu-system-x86_64") and not os.environ.get("CI"):
        pytest.skip("no QEMU: run tests/vm/prepare.sh (CI does)")
    port = free_port()
    key = write_key(tmp_path / "rig.key")  # the VM sees this machine's files (read-only)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "VM_HOSTFWD": f"tcp:127.0.0.1:{port}-:7447"}
    vm = subprocess.Popen(["bash", str(ROOT / "tests" / "vm" / "run.sh"), "1500",
                           f"{sys.executable} tests/bridges/gateway_rig.py --fmus {fmu_dir} --key-file {key}"],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=ROOT)
    where = f"rig1/can0@tcp/127.0.0.1:{port}"
    bus = logger = None
    try:
        # this test's own client: heartbeat, stop frame
        bus = can.Bus(interface="zenoh", channel=where, wait=0, key_file=str(key))
        _wait("heartbeat of the rig's gateway", lambda: bus.last_alive is not None, 900, vm)
        # python-can's own logger on the rig's bus, from this machine
        log = tmp_path / "rig.asc"
        logger = subprocess.Popen([sys.executable, "-X", "faulthandler", "-m", "can.logger", "-i", "zenoh", "-c", where,
                                   "-f", str(log), "--bus-kwargs", f"key_file={key}"],
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        _wait("logger at the gateway", lambda: bus.gateway_stats.get("clients", 0) >= 2 or logger.poll() is not None,
              60, vm)
        assert logger.poll() is None, logger.communicate()[0][-3000:]
        # the node in the rig may still be starting (under emulation it comes up seconds after
        # the gateway): the master sends RESET again until it answers (start_timeout), as it
        # would to a rig that is still booting
        remote = run_scenario(covert2(STOP, zenoh_spec(port, timeout=5.0, start_timeout=START_TIMEOUT,
                                                           bus={"key_file": str(key)})),
                              tmp_path / "two", fmu_dir, make_figures=False)
        _after_heartbeats(bus, 3, vm)  # the rig's counters include the run's last frames
        settled(log)  # and the logger has written what reached it
        interrupt(logger, 120, "python-can's logger on the rig's bus")
        assert remote.result.error is None
        gateway = dict(bus.gateway_stats)  # the rig's counters, from its heartbeat
        # the rig goes silent: its gateway killed at t = 3 s of a second run
        sent = []

        def kill(k, n):
            if k == 300 and not sent:
                bus.send(can.Message(arbitration_id=STOP_ID, data=KILL_DATA, is_extended_id=False))
                sent.append(k)

        with pytest.raises(BridgeTimeout) as info:
            run_scenario(covert2(STOP, zenoh_spec(port, timeout=1.0, bus={"key_file": str(key)})), tmp_path / "killed",
                         fmu_dir, progress=kill, make_figures=False)
        out, _ = vm.communicate(timeout=300)
    finally:
        if vm.poll() is None:  # the run failed early: stop the rig, then the VM
            if bus is not None:
                bus.send(can.Message(arbitration_id=STOP_ID, data=STOP_DATA, is_extended_id=False))
            try:
                vm.communicate(timeout=120)
            except subprocess.TimeoutExpired:
                vm.kill()
        for p in [logger] if logger else []:
            if p.poll() is None:
                p.kill()
        if bus is not None:
            bus.shutdown()
    rig = json.loads([ln for ln in out.splitlines() if ln.startswith("{")][-1])
    assert rig["stopped_by_master"] == "rig-kill" and rig["exit"] == {"gateway": -9, "node": 0}, rig
    assert gateway["lost"] == gateway["reordered"] == gateway["malformed"] == gateway["refused"] == 0, gateway

    # the same run with the node on a local virtual bus: the same frames, so the same numbers
    chan = channel()
    server, _ = serve_f1_ctrl(fmu_dir, "virtual", chan, STOP)
    try:
        local = run_scenario(covert2(STOP, {"f1.ctrl": {"transport": "can", "interface": "virtual", "channel": chan,
                                                         "signals": "used"}}), tmp_path / "local", fmu_dir,
                             make_figures=False)
    finally:
        server.close()
    assert np.array_equal(remote.result.data, local.result.data)
    st = remote.result.stats["remote"]["f1.ctrl"]
    assert st["received"] == 1 + round(STOP / 0.01) + 1 and st["stale"] == st["malformed"] == st["foreign"] == 0

    # a silent rig ends the second run, naming the rig's bus (the kill is asked for at 3.00 s;
    # the rig's own reaction under emulation adds steps: a few, more on a loaded machine)
    assert info.value.component == "f1.ctrl" and 3.0 <= info.value.time <= 6.0, info.value
    assert "zenoh:rig1/can0" in str(info.value)
    _, s, _ = load_results(tmp_path / "killed" / "results.csv")  # what was computed is kept, to the
    assert s["time"][-1] >= info.value.time - 0.05 - 0.02  # last recording instant before the failure

    # the host's recording: the whole bus of the VM, and it replays as that run
    frames = list(can.LogReader(str(log)))
    ids = {m.arbitration_id for m in frames}
    assert len(frames) >= (round(STOP / 0.01) + 1) * 10 and {0x17E, 0x17F, 0x120} <= ids, (len(frames), sorted(ids))
    rx = tmp_path / "replay.log"
    with can.Logger(str(rx)) as w:
        for m in frames:
            m.is_rx = not (0x100 <= m.arbitration_id < 0x120 or m.arbitration_id == 0x17E)
            w.on_message_received(m)
    again = run_scenario(covert2(STOP, {"f1.ctrl": {"transport": "can", "interface": "virtual", "channel": channel(),
                                                     "signals": "used", "replay": str(rx)}}),
                         tmp_path / "replayed", fmu_dir, make_figures=False)
    assert np.array_equal(again.result.data, remote.result.data)
    assert again.result.stats["remote"]["f1.ctrl"]["mismatched_tx"] == 0
    f1 = remote.summary["robots"]["f1"]
    wall = remote.result.wall_time
    print(json.dumps({"stop": STOP, "wall_s": wall, "ms_per_step": 1e3 * wall / remote.result.steps,
                      "killed_at": info.value.time, "recorded": len(frames), "rig": gateway,
                      "rig_start_s": rig["start_s"], "f1_aux_alarm": f1["aux_alarm_time"],
                      "f1_alarm": f1["alarm_time"]}))
