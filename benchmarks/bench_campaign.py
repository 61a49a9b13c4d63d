"""Campaign throughput with 1 and 2 Dask workers, measured in one run: the same runs (noisy
FDI, covert and attack-free runs of the 3-robot formation), each campaign into a fresh folder,
the local cluster's start included, after a warm-up campaign (the first runs on a machine pay
for the file caches). For each: the wall time, runs per second, and what a run costs against
its stepping (the master's loop alone, summed over the runs: the campaign's ``stepping_s``):
inside its worker (``task_per_stepping``: the task's own time over its stepping) and for the
whole campaign (wall time x workers over the stepping: scheduling, transfer, writing, start).

    python benchmarks/bench_campaign.py [--runs 40] [--stop 16] [--before REV]

``--before REV`` first measures the code of git revision REV (a worktree) with this script,
each checkout in a process of its own, then this checkout; the stepping of the same runs is
the same code in both (the step loop), so REV's costs are over this checkout's stepping.
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

FILE = """
[campaign]
name = "bench"
scenario = "attack_free"
stop = {stop}
[campaign.noise]
x = 0.005
y = 0.005
theta = 0.002
v = 0.005
w = 0.005
[sweep]
attack = ["fdi", "covert"]
robot = ["leader", "f1"]
noise = [1.0]
seed = {{range = [0, {seeds}]}}
onset = [13.0]
[calibration]
runs = 2
"""


def measure(runs: int, stop: float, fmus) -> dict:
    """{workers: totals of the campaign with that many workers, and its wall time}."""
    from orchestrator.campaign.execute import run_campaign
    from orchestrator.campaign.plan import load_campaign
    from orchestrator.run.runner import ensure_fmus

    fmus = ensure_fmus(fmus)
    out = {}
    with tempfile.TemporaryDirectory() as td:
        f = Path(td) / "bench.toml"
        f.write_text(FILE.format(stop=stop, seeds=max(1, runs // 4)))
        c = load_campaign(f)
        warm = Path(td) / "warm.toml"  # the first runs on a machine pay for caches (FMU files, imports)
        warm.write_text(FILE.format(stop=14.0, seeds=1))
        run_campaign(load_campaign(warm), Path(td) / "warm", workers=2, fmu_dir=fmus, progress=False)
        for workers in (1, 2):
            t0 = time.perf_counter()
            totals = run_campaign(c, Path(td) / f"w{workers}", workers=workers, fmu_dir=fmus, progress=False)
            totals["wall"] = time.perf_counter() - t0
            assert totals["ran_now"] == len(c.runs) and totals["failed_now"] == 0, totals
            totals["n"] = len(c.runs) + len(c.calibration_runs)
            out[workers] = totals
    return out


def report(label: str, m: dict, stepping: dict) -> None:
    """The figures of one checkout; ``stepping``: {workers: seconds} where it reports none."""
    for workers, t in m.items():
        step = t.get("stepping_s") or stepping.get(workers)
        inside = f"task / stepping {t['task_per_stepping']:.2f}" if t.get("task_per_stepping") else \
            "task / stepping not reported"
        whole = f"wall x workers / stepping {t['wall'] * workers / step:.2f}" if step else ""
        tasks = f" in {t['tasks']} tasks" if t.get("tasks") else ""
        print(f"   {label}: {workers} worker(s): {t['n']} runs{tasks} in {t['wall']:.1f} s, {t['n'] / t['wall']:.2f} "
              f"runs/s; {inside}; {whole}", flush=True)
    print(f"   {label}: 2 workers / 1 worker: {(m[2]['n'] / m[2]['wall']) / (m[1]['n'] / m[1]['wall']):.2f}x",
          flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--stop", type=float, default=16.0)
    ap.add_argument("--fmus")
    ap.add_argument("--before", metavar="REV", help="first measure the code of this git revision (a worktree)")
    ap.add_argument("--code", help=argparse.SUPPRESS)  # the checkout whose code is measured (for --before)
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    sys.path.insert(0, a.code or str(ROOT))
    if a.json:  # one checkout's figures, for the process that compares two
        print(json.dumps(measure(a.runs, a.stop, a.fmus)))
        return
    if not a.before:
        m = measure(a.runs, a.stop, a.fmus)
        report("this checkout", m, {})
        return
    tree = Path(tempfile.mkdtemp(prefix="bench_before_")) / "tree"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), a.before], check=True,
                   capture_output=True)
    try:
        got = {}
        for which, code in (("before", tree), ("after", ROOT)):  # each with its own FMUs, in its own process
            args = [sys.executable, __file__, "--json", "--code", str(code), "--runs", str(a.runs), "--stop",
                    str(a.stop)]
            out = subprocess.run(args, check=True, capture_output=True, text=True, cwd=code).stdout
            got[which] = {int(k): v for k, v in json.loads(out.strip().splitlines()[-1]).items()}
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], capture_output=True)
    print(f"campaign of {got['after'][1]['n']} runs of {a.stop:g} s, {a.before} (before) against this checkout (after)")
    for which in ("before", "after"):
        report(which, got[which], {w: t.get("stepping_s") for w, t in got["after"].items()})
    speed = {w: got["before"][w]["wall"] / got["after"][w]["wall"] for w in (1, 2)}
    print(f"   after / before, runs per second: 1 worker {speed[1]:.2f}x, 2 workers {speed[2]:.2f}x")


if __name__ == "__main__":
    main()
