"""NOT YET COLLECTED (the gateway issue, in progress): under TCG this did not finish within 14
minutes; next step: find where the time goes (the node's start in the VM, the first exchange).

Two machines: the rig is the QEMU VM of tests/vm with a real vcan0, running F1's
controller-observer as a CAN node (``formation serve --can``) and the gateway
(``formation can-gateway``); the master runs here and reaches the gateway over TCP through the
VM's network (QEMU user networking, a forwarded port). Covert case 2, as far as the VM's
speed allows (TCG), equals the local CAN run (python-can virtual bus here) bit for bit: the
same frames cross both; and python-can's logger here records the rig's bus."""

import os
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import can
import numpy as np
import pytest

from orchestrator.runner import run_scenario
from tests.bridges.test_can import channel, covert2, serve_f1_ctrl
from tests.helpers import free_port

ROOT = Path(__file__).resolve().parents[2]
STOP = 2.0


@pytest.fixture
def vm_rig(fmu_dir, tmp_path):
    """The VM running the node and the gateway until the test ends: (host port, log path)."""
    if not shutil.which("qemu-system-x86_64") and not os.environ.get("CI"):
        pytest.skip("no QEMU: run tests/vm/prepare.sh (CI does)")
    port, done = free_port(), tmp_path / f"done-{uuid.uuid4().hex[:6]}"
    py = sys.executable
    cmd = (f"{py} -m orchestrator.cli serve --can --interface socketcan --channel vcan0 --scenario paper2_covert2 "
           f"--signals used --fmus {fmu_dir} f1.ctrl=FollowerController > /tmp/node.log 2>&1 & A=$!; "
           f"while ! grep -q '^ready' /tmp/node.log; do sleep 0.5; done; "  # the gateway once the node is up
           f"{py} -m orchestrator.cli can-gateway --interface socketcan --channel vcan0 --key rig1/can0 "
           f"--listen tcp/0.0.0.0:7447 & B=$!; "
           f"while [ ! -e {done} ]; do sleep 0.3; done; kill $A $B; wait")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "VM_HOSTFWD": f"tcp:127.0.0.1:{port}-:7447"}
    vm = subprocess.Popen(["bash", str(ROOT / "tests" / "vm" / "run.sh"), "900", cmd], env=env, cwd=ROOT,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        yield port, vm
    finally:
        done.touch()
        try:
            out, _ = vm.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            vm.kill()
            out, _ = vm.communicate()
        print(out[-3000:])


def wait_for_rig(port, timeout=300.0):
    """A python-can bus on the rig once its gateway's heartbeat arrives (the VM starts the
    gateway once the node is ready)."""
    bus = can.Bus(interface="zenoh", channel=f"rig1/can0@tcp/127.0.0.1:{port}")
    deadline = time.monotonic() + timeout
    while bus.last_alive is None:
        if time.monotonic() > deadline:
            bus.shutdown()
            pytest.fail(f"the VM's gateway did not answer within {timeout:g} s")
        time.sleep(0.5)
    return bus


@pytest.mark.vm
def test_covert2_over_the_gateway_in_the_vm_equals_the_local_can_run(fmu_dir, tmp_path, vm_rig):
    port, vm = vm_rig
    logger_bus = wait_for_rig(port)  # python-can on the remote bus: it records the rig's traffic
    log = tmp_path / "rig.asc"
    recorder = can.Notifier(logger_bus, [can.Logger(str(log))])
    spec = {"f1.ctrl": {"transport": "can", "interface": "zenoh", "channel": f"rig1/can0@tcp/127.0.0.1:{port}",
                        "signals": "used", "timeout": 30.0}}
    remote = run_scenario(covert2(STOP, spec), tmp_path / "gw", fmu_dir, make_figures=False)
    recorder.stop()
    logger_bus.shutdown()
    chan = channel()
    server, _ = serve_f1_ctrl(fmu_dir, "virtual", chan, STOP)
    try:
        local = run_scenario(covert2(STOP, {"f1.ctrl": {"transport": "can", "interface": "virtual", "channel": chan,
                                                         "signals": "used"}}), tmp_path / "local", fmu_dir,
                             make_figures=False)
    finally:
        server.close()
    assert remote.result.error is None, remote.result.error
    assert np.array_equal(remote.result.data, local.result.data)
    st = remote.result.stats["remote"]["f1.ctrl"]
    assert st["received"] == 1 + int(STOP / 0.01) + 1 and st["stale"] == st["malformed"] == 0
    frames = list(can.LogReader(str(log)))
    assert len(frames) >= int(STOP / 0.01) * 10 and 0x17F in {m.arbitration_id for m in frames}
    assert vm.poll() is None  # the rig still runs
