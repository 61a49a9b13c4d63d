"""Co-simulation benchmark: every figure below is measured in one run of this script.

    python benchmarks/bench_cosim.py [--duration-large 150] [--robots 100] [--huge 300]
                                     [--huge-duration 15] [--skip-large] [--before REV [--rounds 3]]

1. the 3-robot thesis scenario (Paper II covert case 1, 0-150 s, 10 ms, 13 FMUs) co-simulated
   through fmpy and pythonfmu (default recording), against the same laws stepped directly in
   Python (formation_law.direct, no FMI): ratio, real-time factors, overhead per FMU and step;
2. --robots robots in a star (every follower at a place of its own, formation_law.layout: a
   formation the law holds, the closest approach of two robots printed), attack-free,
   --duration-large s: co-simulated with 1 and with 2 worker processes (results compared bit
   for bit), against the direct laws;
3. --huge robots, --huge-duration s, 1 and 2 processes (reported, not compared);

with --before REV, first the thesis scenario's ratio with the code of the git revision REV (a
worktree, its own FMUs) and with this checkout, each in a process of its own, alternated.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from cosim_core.master import Master
from cosim_core.partition import PartitionedMaster
from formation_law.direct import DirectFormation
from formation_law.params import AttackParams
from orchestrator.model.formation import formation_system
from orchestrator.model.formation_config import FormationConfig
from orchestrator.model.scenario import load_scenario, resolve
from orchestrator.report.analysis import closest_approach, robots_of
from orchestrator.run.profile import profile_of
from orchestrator.run.runner import ensure_fmus, make_components, partitions, run_scenario


def star(n):
    """(parents, geometries) of a star of ``n`` robots, checked as a scenario's [formation] is
    (places at least 1 m apart, string amplification within its bound)."""
    cfg = FormationConfig(robots=n, topology="star")
    return cfg.parents(), cfg.geometries("bench_cosim")


def direct(parents, duration, attacks=None, geometries=None):
    f = DirectFormation(parents, attacks or {}, geometries=geometries)
    t0 = time.perf_counter()
    for k in range(int(round(duration / 0.01))):
        f.step(k * 0.01, 0.01)
    return time.perf_counter() - t0


def cosim(system, sc, duration, processes):
    kw = dict(step_size=0.01, start=0.0, stop=duration, record=profile_of(system).record(sc, system),
              record_interval=0.05)
    if processes == 1:
        m = Master(system, make_components(system), **kw)
    else:
        m = PartitionedMaster(system, partitions(system, processes), **kw)
    t0 = time.perf_counter()
    m.setup()
    setup = time.perf_counter() - t0
    res = m.run()
    m.terminate()
    if res.error:
        raise res.error
    return res, setup


def thesis_scenario(fmu_dir, out):
    sc = load_scenario(resolve("paper2_covert1"))
    oc = run_scenario(sc, out, fmu_dir, make_figures=False)
    wall_loop = oc.result.wall_time
    wall_direct = direct([-1, 0, 1], 150.0, {0: AttackParams(mode=2, onset=90.0, duration=2.0, offset_v=0.5,
                                                             offset_w=1.0, sensor_onset=90.0)})
    n_fmu = 13
    print("1. the 3-robot thesis scenario (paper2_covert1, 150 s simulated, 10 ms step, 13 FMUs)")
    print(f"   co-simulated (fmpy + pythonfmu), step loop : {wall_loop:8.2f} s  (real-time factor "
          f"{150.0 / wall_loop:6.2f})")
    print(f"   the same laws stepped directly (no FMI)    : {wall_direct:8.2f} s  (real-time factor "
          f"{150.0 / wall_direct:6.2f})")
    print(f"   ratio co-simulated / direct                : {wall_loop / wall_direct:8.2f}")
    print(f"   per FMU and communication step             : {1e6 * wall_loop / (n_fmu * 15000):8.1f} us, "
          f"of which overhead {1e6 * (wall_loop - wall_direct) / (n_fmu * 15000):6.1f} us")


def fmi3_against_fmi2(rounds: int, robots: int, duration: float):
    """The thesis scenario and an n-robot formation on the FMI 3.0 FMUs and on the FMI 2.0 ones,
    alternated in one run; the results must be identical."""
    dirs = {2: ensure_fmus(fmi=2), 3: ensure_fmus(fmi=3)}
    print("4. the FMI 3.0 FMUs (pythonfmu3) against the FMI 2.0 FMUs (pythonfmu), "
          f"{rounds} rounds alternated")
    walls, data = {2: [], 3: []}, {}
    sc = load_scenario(resolve("paper2_covert1"))
    for _ in range(rounds):
        for fmi in (2, 3):
            with tempfile.TemporaryDirectory() as out:
                oc = run_scenario(sc, out, dirs[fmi], make_figures=False)
                walls[fmi].append(oc.result.wall_time)
                data[fmi] = oc.result.data
    med = {f: sorted(w)[len(w) // 2] for f, w in walls.items()}
    print(f"   paper2_covert1 (13 FMUs, 150 s): FMI 2.0 {med[2]:6.2f} s, FMI 3.0 {med[3]:6.2f} s (medians; rounds "
          f"{', '.join(f'{a:.2f}/{b:.2f}' for a, b in zip(walls[2], walls[3]))}); 3.0 / 2.0 {med[3] / med[2]:5.2f}")
    same = np.array_equal(data[2], data[3])
    print(f"   results bit-identical: {'yes' if same else 'NO'}")
    parents, geoms = star(robots)
    sc = load_scenario(resolve("attack_free"))
    res = {f: cosim(formation_system(parents, dirs[f], geometry=geoms), sc, duration, 1)[0] for f in (2, 3)}
    print(f"   {robots} robots, {duration:g} s, 1 process: FMI 2.0 {res[2].wall_time:6.2f} s, FMI 3.0 "
          f"{res[3].wall_time:6.2f} s; 3.0 / 2.0 {res[3].wall_time / res[2].wall_time:5.2f}; bit-identical: "
          f"{'yes' if np.array_equal(res[2].data, res[3].data) else 'NO'}")
    return same and np.array_equal(res[2].data, res[3].data)


def large(fmu_dir, n, duration, compare_direct=True):
    sc = load_scenario(resolve("attack_free"))
    parents, geoms = star(n)
    system = formation_system(parents, fmu_dir, geometry=geoms)
    n_fmu = len(system.components)
    one, setup1 = cosim(system, sc, duration, 1)
    two, setup2 = cosim(system, sc, duration, 2)
    ca = closest_approach(one, robots_of(system))
    print(f"   {n} robots in a star ({n_fmu} FMUs), {duration:g} s simulated; closest approach of two robots "
          f"{ca['distance']:.2f} m ({' and '.join(ca['robots'])} at t = {ca['t']:.2f} s):")
    print(f"   1 process   : {one.wall_time:8.2f} s  (setup {setup1:5.2f} s, real-time factor "
          f"{duration / one.wall_time:6.2f})")
    print(f"   2 processes : {two.wall_time:8.2f} s  (setup {setup2:5.2f} s, real-time factor "
          f"{duration / two.wall_time:6.2f}), {one.wall_time / two.wall_time:5.2f}x faster")
    same = one.columns == two.columns and np.array_equal(one.data, two.data)
    print(f"   results of 1 and 2 processes bit-identical: {'yes' if same else 'NO'} "
          f"({one.data.shape[0]} rows x {one.data.shape[1]} columns)")
    if compare_direct:
        wall_direct = direct(parents, duration, geometries=geoms)
        print(f"   direct laws : {wall_direct:8.2f} s; co-simulated / direct {one.wall_time / wall_direct:5.2f} "
              f"(1 process), {two.wall_time / wall_direct:5.2f} (2 processes)")
    return same


_ONE = """
import sys, tempfile, time
sys.path.insert(0, sys.argv[1])
try:
    from orchestrator.run.runner import ensure_fmus, run_scenario
    from orchestrator.model.scenario import load_scenario, resolve
except ImportError:  # a revision before the application's folders
    from orchestrator.runner import ensure_fmus, run_scenario
    from orchestrator.scenario import load_scenario, resolve
from formation_law.direct import DirectFormation
from formation_law.params import AttackParams
with tempfile.TemporaryDirectory() as d:
    oc = run_scenario(load_scenario(resolve("paper2_covert1")), d, ensure_fmus(), make_figures=False)
f = DirectFormation([-1, 0, 1], {0: AttackParams(mode=2, onset=90.0, duration=2.0, offset_v=0.5, offset_w=1.0,
                                                 sensor_onset=90.0)})
t = time.perf_counter()
for k in range(15000):
    f.step(k * 0.01, 0.01)
print(oc.result.wall_time, time.perf_counter() - t)
"""


def before_and_after(rev: str, rounds: int):
    """The thesis scenario's co-simulated / direct ratio with the code of ``rev`` and with this
    checkout, alternated, each run in a fresh process (the same machine, the same minutes)."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    tree = Path(tempfile.mkdtemp(prefix="bench_before_")) / "tree"
    subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", str(tree), rev], check=True,
                   capture_output=True)
    ratios, walls = {"before": [], "after": []}, {"before": [], "after": []}
    try:
        for _ in range(rounds):
            for which, where in (("before", tree), ("after", root)):
                out = subprocess.run([sys.executable, "-c", _ONE, str(where)], check=True, capture_output=True,
                                     text=True, cwd=where).stdout.split()
                ratios[which].append(float(out[0]) / float(out[1]))
                walls[which].append((float(out[0]), float(out[1])))
    finally:
        subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(tree)], capture_output=True)
    b, a = float(np.median(ratios["before"])), float(np.median(ratios["after"]))
    print(f"0. the thesis scenario's co-simulated / direct ratio, {rev} against this checkout, {rounds} rounds "
          "alternated")
    print(f"   before {b:5.2f} (rounds {', '.join(f'{x:.2f}' for x in ratios['before'])}), after {a:5.2f} (rounds "
          f"{', '.join(f'{x:.2f}' for x in ratios['after'])}): after / before {a / b:5.3f}")
    # the ratio's two terms apart: laws made faster lower its denominator too
    med = {w: np.median(np.array(v), axis=0) for w, v in walls.items()}
    per = {w: 1e6 * (c - d) / (13 * 15000) for w, (c, d) in med.items()}
    for w in ("before", "after"):
        print(f"   {w:6s}: co-simulated {med[w][0]:6.2f} s, direct {med[w][1]:6.2f} s, overhead per FMU and step "
              f"{per[w]:5.1f} us (medians)")
    print(f"   after / before: co-simulated {med['after'][0] / med['before'][0]:5.3f}, direct "
          f"{med['after'][1] / med['before'][1]:5.3f}, overhead per FMU and step {per['after'] / per['before']:5.3f}")
    print()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--before", metavar="REV", help="also measure the thesis scenario's ratio with this git revision")
    ap.add_argument("--rounds", type=int, default=3, help="rounds of --before (alternated)")
    ap.add_argument("--duration-large", type=float, default=15.0)
    ap.add_argument("--robots", type=int, default=100)
    ap.add_argument("--huge", type=int, default=300)
    ap.add_argument("--huge-duration", type=float, default=5.0)
    ap.add_argument("--skip-large", action="store_true")
    ap.add_argument("--fmi3", action="store_true", help="also: the FMI 3.0 FMUs against the FMI 2.0 ones")
    ap.add_argument("--fmi3-robots", type=int, default=20)
    args = ap.parse_args()
    if args.before:
        before_and_after(args.before, args.rounds)
    fmu_dir = ensure_fmus()
    with tempfile.TemporaryDirectory() as out:
        thesis_scenario(fmu_dir, out)
    if args.fmi3:
        print()
        if not fmi3_against_fmi2(args.rounds, args.fmi3_robots, args.duration_large):
            raise SystemExit("the FMI 3.0 FMUs' results differ from the FMI 2.0 ones")
    if args.skip_large:
        return
    print()
    print("2. a large formation, attack-free, default recording every 0.05 s")
    ok = large(fmu_dir, args.robots, args.duration_large)
    print()
    print("3. a larger one")
    ok &= large(fmu_dir, args.huge, args.huge_duration, compare_direct=False)
    if not ok:
        raise SystemExit("partitioned results differ from the single-process run")


if __name__ == "__main__":
    main()
