"""Cost per step of a plant on real-drive transports, measured in one run: the leader's plant
and controller-observer tracking the cart for --duration seconds, all FMUs, then the plant on
two simulated ODrives (CANSimple through ODrive's DBC) and on two simulated CiA 402 drives
(canopen: RPDO, SYNC, TPDO), each on a python-can virtual bus in this process (the drives'
simulation included in the cost).

    python benchmarks/bench_drives.py [--duration 60]
"""

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main():
    from orchestrator.runner import ensure_fmus
    from tests.bridges.odrive_run import run as odrive_run
    from tests.bridges.test_cia402 import run as cia_run

    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--fmus")
    args = ap.parse_args()
    fmu_dir = ensure_fmus(args.fmus)
    steps = int(round(args.duration / 0.01))
    walls = {}
    for name, fn in (("all FMUs", lambda: odrive_run(fmu_dir, args.duration, firmware=None)),
                     ("ODrive (CANSimple, cyclic estimates)", lambda: odrive_run(fmu_dir, args.duration)),
                     ("ODrive (CANSimple, RTR estimates)", lambda: odrive_run(fmu_dir, args.duration,
                                                                              encoder="request")),
                     ("CiA 402 (RPDO + SYNC + TPDO)", lambda: cia_run(fmu_dir, args.duration))):
        t0 = time.perf_counter()
        res = fn()[0]
        walls[name] = time.perf_counter() - t0
        assert res.error is None, res.error
    base = walls["all FMUs"]
    print(f"{args.duration:g} s simulated, {steps} steps of 10 ms, wall times of this run:")
    for name, w in walls.items():
        extra = (w - base) / steps * 1e6
        print(f"  {name:40s} {w:7.2f} s" + ("" if name == "all FMUs" else
                                            f"  +{extra:6.0f} us/step, {w / base:4.2f} x the all-FMU run"))


if __name__ == "__main__":
    main()
