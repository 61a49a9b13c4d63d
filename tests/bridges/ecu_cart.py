"""The reference cart served by the C ECU (ecu/cart_ecu.c, no Python) over SocketCAN, the
leader's plant and controller-observer in this master, against the all-FMU run.

    python tests/bridges/ecu_cart.py --ecu BUILD/cart_ecu --channel vcan0 --stop 60

Prints one JSON line (the largest differences, the ECU's own count of exchanges, "ok" when the
differences are within the DBC's quantization as the closed loop carries it). Exit status 0
when ok. Run on vcan0 by tests/bridges/test_ecu.py, inside the VM where the kernel lacks CAN.
"""

import argparse
import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

# cart pose quantized at 1e-5 m and 1e-6 rad (the DBC), which the leader then tracks
TOLERANCE = {"pose": 1e-4, "track": 1e-4}


def run(fmu_dir, stop, cart_remote=None):
    from cosim_core.component import LocalFMU
    from cosim_core.master import Master
    from orchestrator.model.formation import leader_pair_system
    from orchestrator.run.runner import make_components

    s = leader_pair_system(fmu_dir, {"init.x": -0.3, "init.y": 0.2, "init.theta": 0.05}, {"init.theta_R": 0.0})
    if cart_remote:
        s.components["cart"].remote = cart_remote
        comps = make_components(s)
    else:
        comps = {n: LocalFMU(n, c.source) for n, c in s.components.items()}
    rec = [("plant", "pose.x"), ("plant", "pose.y"), ("ctrl", "track.e_norm"), ("cart", "pose.x"), ("cart", "pose.y")]
    m = Master(s, comps, 0.01, 0.0, stop, record=rec)
    try:
        m.setup()
        return m.run()
    finally:
        m.terminate()


def main():
    from orchestrator.run.runner import ensure_fmus

    ap = argparse.ArgumentParser()
    ap.add_argument("--ecu", required=True)
    ap.add_argument("--interface", default="socketcan")
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument("--stop", type=float, default=60.0)
    ap.add_argument("--fmus")
    args = ap.parse_args()
    fmu_dir = ensure_fmus(args.fmus)
    local = run(fmu_dir, args.stop)
    ecu = subprocess.Popen([args.ecu, args.channel], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:  # no wait for the ECU here: the master sends RESET again until it answers (start_timeout)
        remote = run(fmu_dir, args.stop, {"transport": "can", "interface": args.interface, "channel": args.channel,
                                          "base_id": 0x100, "timeout": 2.0,
                                          "start_timeout": 120.0})
    finally:
        ecu.send_signal(signal.SIGTERM)
        out, err = ecu.communicate(timeout=10)
    d = np.abs(remote.data - local.data)
    diff = {"plant.pose": float(d[:, 1:3].max()), "track": float(d[:, 3].max()), "cart.pose": float(d[:, 4:6].max())}
    ok = (remote.error is None and diff["plant.pose"] < TOLERANCE["pose"] and diff["track"] < TOLERANCE["track"]
          and diff["cart.pose"] <= 1e-5 and ecu.returncode == 0)
    print(json.dumps({"ok": ok, "error": None if remote.error is None else str(remote.error), "max_abs_diff": diff,
                      "ecu": out.strip().splitlines()[-1] if out.strip() else err[-500:],
                      "stats": remote.stats.get("remote", {}).get("cart"), "steps": remote.steps}))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
