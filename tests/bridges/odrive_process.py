"""The simulated ODrive pair served by another process (``python -m bridges.odrive.sim
--lockstep``: the bit-exact comparison; the free-running pair is scripts/drives.py's) on a real
bus, the leader's plant on it in this master, against the all-FMU run.

    python tests/bridges/odrive_process.py --interface socketcan --channel vcan0 --stop 10

Prints one JSON line ("ok" when the run tracks the all-FMU one within 0.1 mm); exit 0 when ok.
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


def main():
    from cosim_core.component import LocalFMU
    from cosim_core.master import Master
    from orchestrator.model.formation import leader_pair_system
    from orchestrator.run.runner import ensure_fmus, make_components
    from tests.bridges.odrive_run import X0
    from tests.helpers import Output

    ap = argparse.ArgumentParser()
    ap.add_argument("--interface", default="socketcan")
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument("--stop", type=float, default=10.0)
    ap.add_argument("--fmus")
    args = ap.parse_args()
    fmu_dir = ensure_fmus(args.fmus)

    def run(remote=None):
        s = leader_pair_system(fmu_dir, dict(zip(("init.x", "init.y", "init.theta"), X0)), {"init.theta_R": 0.0})
        if remote:
            s.components["plant"].remote = remote
            comps = make_components(s)
        else:
            comps = {n: LocalFMU(n, c.source) for n, c in s.components.items()}
        m = Master(s, comps, 0.01, 0.0, args.stop, record=[("plant", "pose.x"), ("plant", "pose.y")])
        try:
            m.setup()
            return m.run()
        finally:
            m.terminate()

    local = run()
    sim = subprocess.Popen([sys.executable, "-m", "bridges.odrive.sim", "--interface", args.interface, "--channel",
                            args.channel, "--x0", *map(str, X0), "--lockstep"], stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    output = Output(sim)
    try:  # no wait here: the master waits for the drives' heartbeats (start_timeout)
        res = run({"transport": "odrive", "interface": args.interface, "channel": args.channel, "timeout": 2.0,
                   "lockstep": True,
                   "start_timeout": 120.0})
    except Exception as exc:  # reported with what the drives printed
        res = exc
    finally:
        sim.send_signal(signal.SIGTERM)
        sim_out = output.all(timeout=10)
    if isinstance(res, Exception):
        print(json.dumps({"ok": False, "error": str(res), "sim_output": sim_out[-2000:]}))
        return 1
    diff = float(np.abs(res.data[:, 1:3] - local.data[:, 1:3]).max())
    ok = res.error is None and diff < 1e-4 and sim.returncode == 0
    print(json.dumps({"ok": ok, "error": None if res.error is None else str(res.error), "max_abs_diff_pose": diff,
                      "stats": res.stats.get("remote", {}).get("plant"), "sim_rc": sim.returncode}))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
