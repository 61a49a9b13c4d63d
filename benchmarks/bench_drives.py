"""Cost per step of a plant on real-drive transports, measured in one run: the leader's plant
and controller-observer tracking the cart for --duration seconds.

- lockstep: all FMUs, then the plant on the lockstep simulated pairs (ODrive, CiA 402) on a
  python-can virtual bus in this process: the transports' wall cost per step (the drives'
  simulation included);
- free-running (root: a network namespace, python-can udp_multicast): each simulated pair
  in its own process, as hardware, on its own clock. A step then lasts its period by design
  (the feedback is read at its end), so the cost is the master's CPU time per step above the
  all-FMU run; with the age of the feedback each step used (p50/p99/max) and, for CiA 402, the
  SYNC-to-TPDO latency.

    python benchmarks/bench_drives.py [--duration 20]
"""

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
GROUP = "239.74.164.31"


def lockstep(fmu_dir, duration, steps):
    from tests.bridges.odrive_run import run as odrive_run
    from tests.bridges.test_cia402 import run as cia_run

    walls = {}
    for name, fn in (("all FMUs", lambda: odrive_run(fmu_dir, duration, firmware=None)),
                     ("ODrive (CANSimple, cyclic estimates)", lambda: odrive_run(fmu_dir, duration)),
                     ("ODrive (CANSimple, RTR estimates)", lambda: odrive_run(fmu_dir, duration, encoder="request")),
                     ("CiA 402 (RPDO + SYNC + TPDO)", lambda: cia_run(fmu_dir, duration))):
        t0 = time.perf_counter()
        res = fn()[0]
        walls[name] = time.perf_counter() - t0
        assert res.error is None, res.error
    base = walls["all FMUs"]
    print(f"lockstep: {duration:g} s simulated, {steps} steps of 10 ms, wall times of this run:")
    for name, w in walls.items():
        extra = (w - base) / steps * 1e6
        print(f"  {name:40s} {w:7.2f} s" + ("" if name == "all FMUs" else
                                            f"  +{extra:6.0f} us/step, {w / base:4.2f} x the all-FMU run"))


def free_running(fmu_dir, duration, steps):
    from cosim_core.component import LocalFMU
    from cosim_core.master import Master
    from orchestrator.model.formation import leader_pair_system
    from orchestrator.run.runner import make_components

    def run(remote):
        s = leader_pair_system(fmu_dir, {}, {"init.theta_R": 0.0})
        if remote:
            s.components["plant"].remote = remote
            comps = make_components(s)
        else:
            comps = {n: LocalFMU(n, c.source) for n, c in s.components.items()}
        m = Master(s, comps, 0.01, 0.0, duration, record=[("plant", "pose.x")], realtime=1.0)
        try:
            m.setup()
            c0, w0 = time.process_time(), time.perf_counter()
            res = m.run()
            return res, time.process_time() - c0, time.perf_counter() - w0
        finally:
            m.terminate()

    rows = {"all FMUs (paced)": run(None)}
    for drive, extra in (("odrive", ["--encoder-rate-ms", "10"]), ("odrive", ["--encoder-rate-ms", "2"]),
                         ("cia402", [])):
        sim = subprocess.Popen([sys.executable, "-m", f"bridges.{drive}.sim", "--interface", "udp_multicast",
                                "--channel", GROUP, *extra], stdout=subprocess.PIPE, text=True, cwd=ROOT)
        try:
            sim.stdout.readline()
            label = f"{drive} free-running" + (f", estimates every {extra[1]} ms" if extra else ", SYNC per step")
            rows[label] = run({"transport": drive, "interface": "udp_multicast", "channel": GROUP, "timeout": 2.0})
        finally:
            sim.terminate()
            sim.wait(timeout=20)
    base = rows["all FMUs (paced)"][1]
    print(f"free-running, realtime 1.0: {duration:g} s, {steps} steps; CPU of this master process per step:")
    for name, (res, cpu, wall) in rows.items():
        assert res.error is None, res.error
        st = res.stats.get("remote", {}).get("plant", {})
        ages = " ".join(f"{k[7:]} {v['p50']:.2f}/{v['p99']:.2f}/{v['max']:.2f} ms" for k, v in st.items()
                        if k.startswith("age_ms_"))
        sync = st.get("sync_to_pdo_ms")
        print(f"  {name:44s} wall {wall:6.2f} s, CPU {cpu / steps * 1e6:6.0f} us/step"
              + ("" if name.startswith("all") else f" (+{(cpu - base) / steps * 1e6:5.0f}); age p50/p99/max {ages}")
              + (f"; SYNC->TPDO {sync['p50']:.2f}/{sync['p99']:.2f}/{sync['max']:.2f} ms" if sync else "")
              + f"; overruns {res.stats['realtime']['overruns']}")


def main(argv=None):
    from orchestrator.run.runner import ensure_fmus
    from scripts.netns import available, in_namespace

    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--fmus")
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    fmu_dir = ensure_fmus(args.fmus)
    steps = int(round(args.duration / 0.01))
    if not args.inside:
        lockstep(fmu_dir, args.duration, steps)
        if not available():
            print("free-running: skipped (needs root and iproute2 for a network namespace)")
            return 0
        sys.stdout.flush()
        return in_namespace(__file__, [*argv, "--fmus", str(fmu_dir)])
    os.environ.setdefault("PYTHONPATH", str(ROOT))
    free_running(fmu_dir, args.duration, steps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
