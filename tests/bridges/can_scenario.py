"""Covert case 2 with F1's controller-observer behind a CAN bus, against the all-local run.

    python tests/bridges/can_scenario.py --interface socketcan --channel vcan0 --stop 150 --out DIR

The node is `formation serve --can` in another process (or a thread with --thread); the master
runs the scenario with ``f1.ctrl`` remote. Prints one JSON line: wall times, the largest
difference per recorded column group, the detection results of both runs, and "ok" when every
difference is within the tolerance that the DBC's quantization explains (TOLERANCE below).
Exit status 0 when ok. Used by the tests on a virtual bus, over udp_multicast in a network
namespace and over SocketCAN vcan0 (in a VM where the kernel lacks CAN).
"""

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

# largest |CAN - local| allowed per column suffix: quantization of the DBC (1e-5 m, 1e-6 rad,
# 1e-6 m/s, 1e-5 N) amplified by the closed loop over the run
TOLERANCE = {"pose.x": 5e-3, "pose.y": 5e-3, "pose.theta": 1e-3, "sep.L": 5e-3, "sep.psi": 1e-3, "vel.v": 1e-3,
             "vel.w": 1e-3, "torque.tau_v": 2e-2, "torque.tau_w": 2e-2, "residual.norm": 1e-3}


def main():
    from orchestrator.model.scenario import load_scenario, resolve
    from orchestrator.run.runner import ensure_fmus, run_scenario

    ap = argparse.ArgumentParser()
    ap.add_argument("--interface", required=True)
    ap.add_argument("--channel", required=True)
    ap.add_argument("--stop", type=float, default=150.0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--fmus")
    ap.add_argument("--thread", action="store_true", help="serve the node in a thread of this process")
    ap.add_argument("--timeout", type=float, default=0.5)
    args = ap.parse_args()
    out = Path(args.out)
    fmu_dir = ensure_fmus(args.fmus)

    def scenario():
        sc = load_scenario(resolve("paper2_covert2"))
        return sc.replace(run={"stop": args.stop})

    t0 = time.perf_counter()
    local = run_scenario(scenario(), out / "local", fmu_dir, make_figures=False)
    wall_local = time.perf_counter() - t0
    server = proc = None
    if args.thread:
        from bridges.can import CanNode, CanServer, layout_for, open_bus
        from bridges.common import HostedComponent
        from cosim_core.component import LocalFMU
        from orchestrator.run.runner import component_plan

        params, ins, outs = component_plan(scenario(), fmu_dir, "f1.ctrl")
        comp = LocalFMU("f1.ctrl", fmu_dir / "FollowerController.fmu")
        bus = open_bus(args.interface, args.channel)
        server = CanServer([CanNode(HostedComponent("f1.ctrl", comp), layout_for(comp.variables, 0x100, ins, outs),
                                    bus, parameters=params)], bus)
    else:
        proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "serve", "--can", "--interface",
                                 args.interface, "--channel", args.channel, "--scenario", "paper2_covert2",
                                 "--signals", "used", "--fmus", str(fmu_dir), "f1.ctrl=FollowerController"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
        from tests.helpers import wait_line

        try:
            wait_line(proc, lambda ln: ln.strip() == "ready", 300, "the CAN node (formation serve --can)")
        except AssertionError as exc:
            proc.kill()
            raise SystemExit(str(exc)) from None
    try:
        sc = scenario().replace(remote={"f1.ctrl": {"transport": "can", "interface": args.interface,
                                                    "channel": args.channel, "signals": "used",
                                                    "timeout": args.timeout}})
        t0 = time.perf_counter()
        remote = run_scenario(sc, out / "can", fmu_dir, make_figures=False)
        wall_can = time.perf_counter() - t0
    finally:
        if server is not None:
            server.close()
        if proc is not None:
            proc.terminate()
            proc.wait(timeout=20)
    cols = local.result.columns
    diff = np.abs(remote.result.data - local.result.data).max(axis=0)
    worst = {}
    ok = True
    for c, dv in zip(cols, diff):
        for suffix, tol in TOLERANCE.items():
            if c.endswith(suffix):
                worst[suffix] = max(worst.get(suffix, 0.0), float(dv))
                ok &= bool(dv <= tol)
    detect = {k: {r: (i["alarm_time"], i["aux_alarm_time"]) for r, i in s.summary["robots"].items()}
              for k, s in (("local", local), ("can", remote))}
    ok &= detect["local"] == detect["can"]
    print(json.dumps({"ok": ok, "interface": args.interface, "channel": args.channel, "stop": args.stop,
                      "wall_local_s": round(wall_local, 2), "wall_can_s": round(wall_can, 2),
                      "max_abs_diff": worst, "tolerance": TOLERANCE, "detection": detect,
                      "stats": remote.result.stats["remote"]["f1.ctrl"]}), flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
