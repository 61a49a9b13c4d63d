"""Co-simulation benchmark: prints wall times, the FMI overhead ratio and real-time factors.

    python benchmarks/bench_cosim.py [--duration-large 15]

1. the 3-robot thesis scenario (Paper II covert case 1, 0-150 s, 10 ms) co-simulated with
   the FMUs through fmpy, default recording;
2. the same control laws stepped directly in Python (formation_law.direct, no FMI);
3. their ratio and the real-time factors;
4. formations of 3, 30 and 100 robots on trees of depth <= 3 (attack-free, nothing recorded),
   simulated for --duration-large seconds (default 15 s; the 150 s figure is extrapolated
   linearly and marked as such).
"""

from __future__ import annotations

import argparse
import time

from formation_law.direct import DirectFormation
from formation_law.params import AttackParams
from orchestrator.core.master import Master
from orchestrator.formation import formation_system, tree_depth, tree_parents
from orchestrator.runner import ensure_fmus, make_components, run_scenario
from orchestrator.scenario import load_scenario, resolve


def branching_for(n, depth=3):
    k = 1
    while sum(k ** i for i in range(depth + 1)) < n:
        k += 1
    return k


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration-large", type=float, default=15.0)
    ap.add_argument("--out", default="/tmp/formation_bench")
    args = ap.parse_args()
    fmu_dir = ensure_fmus()

    sc = load_scenario(resolve("paper2_covert1"))
    t0 = time.perf_counter()
    oc = run_scenario(sc, args.out, fmu_dir, make_figures=False)
    wall_total = time.perf_counter() - t0
    wall_loop = oc.result.wall_time

    t0 = time.perf_counter()
    f = DirectFormation([-1, 0, 1], {0: AttackParams(mode=2, onset=90.0, duration=2.0, offset_v=0.5, offset_w=1.0,
                                                     sensor_onset=90.0)})
    for k in range(15000):
        f.step(k * 0.01, 0.01)
    wall_direct = time.perf_counter() - t0

    print("3-robot thesis scenario (paper2_covert1, 150 s simulated, 10 ms step, 13 FMUs)")
    print(f"  co-simulated (fmpy + pythonfmu), step loop     : {wall_loop:8.2f} s  (real-time factor "
          f"{150.0 / wall_loop:6.2f})")
    print(f"  co-simulated, whole run (setup, CSV, summary)   : {wall_total:8.2f} s")
    print(f"  same laws stepped directly in Python (no FMI)   : {wall_direct:8.2f} s  (real-time factor "
          f"{150.0 / wall_direct:6.2f})")
    print(f"  ratio co-simulated / direct                     : {wall_loop / wall_direct:8.2f}")
    print(f"  per FMU per communication step                  : {1e6 * wall_loop / (13 * 15000):8.1f} us")
    print()
    print(f"formations on trees of depth <= 3, attack-free, {args.duration_large:g} s simulated, nothing recorded")
    for n in (3, 30, 100):
        k = branching_for(n)
        parents = tree_parents(n, "tree" if n > 3 else "right-wing", k)
        system = formation_system(parents, fmu_dir)
        comps = make_components(system)
        m = Master(system, comps, 0.01, 0.0, args.duration_large, record=[])
        t0 = time.perf_counter()
        m.setup()
        setup = time.perf_counter() - t0
        res = m.run()
        m.terminate()
        if res.error:
            raise res.error
        print(f"  {n:3d} robots ({len(comps):3d} FMUs, depth {tree_depth(parents)}, branching {k}): "
              f"setup {setup:6.2f} s, run {res.wall_time:8.2f} s, real-time factor "
              f"{args.duration_large / res.wall_time:6.2f}, "
              f"150 s extrapolated {res.wall_time * 150 / args.duration_large:8.1f} s")


if __name__ == "__main__":
    main()
