"""Real processes on SocketCAN vcan0 (here if the kernel has it, else in the VM of tests/vm).

An external ECU with no Python on it: ecu/cart_ecu.c, built here against the C encoders and
decoders that `cantools generate_c_source` writes from the cart's DBC (`formation dbc`),
serves the reference cart; the leader tracks it as it tracks the cart FMU, within the DBC's
quantization. The simulated ODrive pair served by a process of its own."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "tests" / "bridges" / "ecu_cart.py"


@pytest.fixture(scope="module")
def ecu(fmu_dir, tmp_path_factory):
    from orchestrator.cli import main

    d = tmp_path_factory.mktemp("ecu")
    assert main(["dbc", "attack_free", "cart", "--out", str(d / "cart.dbc"), "--base-id", "0x100", "--fmus",
                 str(fmu_dir)]) == 0
    subprocess.run([sys.executable, "-m", "cantools", "generate_c_source", str(d / "cart.dbc"), "--database-name",
                    "cart", "--output-directory", str(d)], check=True, capture_output=True)
    if shutil.which("gcc") is None:
        pytest.fail("gcc is needed to build the ECU (Debian: build-essential)")
    subprocess.run(["gcc", "-O2", "-Wall", "-Wextra", "-Werror", "-I", str(d), str(ROOT / "ecu" / "cart_ecu.c"),
                    str(d / "cart.c"), "-lm", "-o", str(d / "cart_ecu")], check=True)
    return d / "cart_ecu"


def on_vcan0(args, host_stop, vm_stop) -> dict:
    """Run a script on vcan0: here if this kernel has it (``host_stop``), else in the VM of
    tests/vm (``vm_stop``: the guest runs ~10x slower under TCG); its last JSON line."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    if Path("/sys/class/net/vcan0").exists():
        proc = subprocess.run([sys.executable, *args, "--stop", str(host_stop)], capture_output=True, text=True,
                              timeout=900, env=env, cwd=ROOT)
    else:
        if not shutil.which("qemu-system-x86_64") and not os.environ.get("CI"):
            pytest.skip("no vcan0 and no QEMU: run tests/vm/prepare.sh (CI does)")
        cmd = " ".join([sys.executable, *args, "--stop", str(vm_stop)])
        proc = subprocess.run(["bash", str(ROOT / "tests" / "vm" / "run.sh"), "1200", cmd], capture_output=True,
                              text=True, timeout=1500, env=env, cwd=ROOT)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert lines, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = json.loads(lines[-1])
    assert proc.returncode == 0 and out["ok"], out
    return out


@pytest.mark.vm
def test_c_ecu_serves_the_cart_on_vcan0(fmu_dir, ecu):
    out = on_vcan0([str(SCRIPT), "--ecu", str(ecu), "--channel", "vcan0", "--fmus", str(fmu_dir)], 60, 10)
    assert "exchanges" in out["ecu"] and out["stats"]["received"] > 0


@pytest.mark.vm
def test_simulated_odrive_pair_served_by_another_process_on_vcan0(fmu_dir):
    """`python -m bridges.odrive.sim` in its own process, the master in another, on vcan0."""
    out = on_vcan0([str(ROOT / "tests" / "bridges" / "odrive_process.py"), "--channel", "vcan0", "--fmus",
                    str(fmu_dir)], 60, 5)
    assert out["stats"]["received"] > 0 and out["stats"]["firmware"] == "0.6.10"
