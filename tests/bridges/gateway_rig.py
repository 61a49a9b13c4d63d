"""The rig of the two-machine gateway test, run inside the VM of tests/vm (a real vcan0):
F1's controller-observer served as a CAN node (`formation serve --can`) and the gateway
(`formation can-gateway`), each its own process, as on a test rig's computer. They run until
the master, on the other machine, puts the stop frame (STOP_ID, STOP_DATA) on the rig's bus
through the gateway; then both get SIGTERM and one JSON line reports their exit codes, the
gateway's counters and how long each start took. KILL_DATA instead: the gateway is killed
(SIGKILL, as a crash or a cut cable), to show what the master does when the rig goes silent.

    python tests/bridges/gateway_rig.py --fmus DIR --listen tcp/0.0.0.0:7447 [--seconds 900] [--key-file K]
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can

ROOT = Path(__file__).resolve().parents[2]
STOP_ID, STOP_DATA, KILL_DATA = 0x7F0, b"rig-stop", b"rig-kill"


def start(cmd, ready, log, limit):
    """Start ``cmd``; wait until its stdout has a line starting with ``ready``."""
    out = open(log, "w+")
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", *cmd], stdout=out, stderr=subprocess.STDOUT,
                            cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit:
        out.seek(0)
        if any(ln.startswith(ready) for ln in out.read().splitlines()):
            return proc, out, time.monotonic() - t0
        if proc.poll() is not None:
            break
        time.sleep(0.3)
    out.seek(0)
    raise SystemExit(f"{cmd[0]} did not start: {out.read()[-2000:]}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fmus", required=True)
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument("--listen", default="tcp/0.0.0.0:7447")
    ap.add_argument("--seconds", type=float, default=900.0)
    ap.add_argument("--key-file", help="the gateway's key file (beyond loopback it needs one, or --open)")
    a = ap.parse_args()
    node, node_log, t_node = start(["serve", "--can", "--interface", "socketcan", "--channel", a.channel,
                                    "--scenario", "paper2_covert2", "--signals", "used", "--fmus", a.fmus,
                                    "f1.ctrl=FollowerController"], "ready", "/tmp/node.log", 600)
    bus = can.Bus(interface="socketcan", channel=a.channel,
                  can_filters=[{"can_id": STOP_ID, "can_mask": 0x7FF, "extended": False}])
    gw, gw_log, t_gw = start(["can-gateway", "--interface", "socketcan", "--channel", a.channel, "--key", "rig1/can0",
                              "--listen", a.listen, *(["--key-file", a.key_file] if a.key_file else ["--open"])],
                             "can-gateway", "/tmp/gateway.log", 600)
    print(f"rig up: node {t_node:.1f} s, gateway {t_gw:.1f} s", flush=True)
    t0, stopped = time.monotonic(), None
    while time.monotonic() - t0 < a.seconds and not stopped:
        msg = bus.recv(timeout=1.0)
        if msg is not None and bytes(msg.data) in (STOP_DATA, KILL_DATA):
            stopped = bytes(msg.data).decode()
            if stopped == "rig-kill":
                gw.kill()
        if node.poll() is not None or gw.poll() is not None:
            break
    bus.shutdown()
    codes = {}
    for name, proc in (("gateway", gw), ("node", node)):
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            codes[name] = proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            codes[name] = "killed"
    gw_log.seek(0)
    stats = [ln.split(": ", 1)[1] for ln in gw_log.read().splitlines() if ln.startswith("can-gateway rig1/can0: {")]
    node_log.seek(0)
    print(json.dumps({"stopped_by_master": stopped, "exit": codes, "start_s": {"node": t_node, "gateway": t_gw},
                      "gateway": json.loads(stats[-1]) if stats else None,
                      "node_log": node_log.read()[-1500:]}), flush=True)
    expected = {"gateway": -signal.SIGKILL if stopped == "rig-kill" else 0, "node": 0}
    return 0 if stopped and codes == expected else 1


if __name__ == "__main__":
    sys.exit(main())
