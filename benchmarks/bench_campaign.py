"""Campaign throughput with 1 and 2 Dask workers, measured in one run: the same runs (noisy
FDI, covert and attack-free runs of the 3-robot formation), each campaign into a fresh folder,
the local cluster's start included, after a warm-up campaign (the first runs on a machine pay
for the file caches).

    python benchmarks/bench_campaign.py [--runs 40] [--stop 16]
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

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


def main():
    from orchestrator.campaign.execute import run_campaign
    from orchestrator.campaign.plan import load_campaign
    from orchestrator.run.runner import ensure_fmus

    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--stop", type=float, default=16.0)
    ap.add_argument("--fmus")
    a = ap.parse_args()
    fmus = ensure_fmus(a.fmus)
    rates = {}
    with tempfile.TemporaryDirectory() as td:
        f = Path(td) / "bench.toml"
        f.write_text(FILE.format(stop=a.stop, seeds=max(1, a.runs // 4)))
        c = load_campaign(f)
        warm = Path(td) / "warm.toml"  # the first runs on a machine pay for caches (FMU files, imports)
        warm.write_text(FILE.format(stop=14.0, seeds=1))
        run_campaign(load_campaign(warm), Path(td) / "warm", workers=2, fmu_dir=fmus, progress=False)
        for workers in (1, 2):
            t0 = time.perf_counter()
            totals = run_campaign(c, Path(td) / f"w{workers}", workers=workers, fmu_dir=fmus, progress=False)
            wall = time.perf_counter() - t0
            assert totals["ran_now"] == len(c.runs) and totals["failed_now"] == 0, totals
            rates[workers] = len(c.runs) / wall
            print(f"{workers} worker(s): {len(c.runs)} runs of {a.stop:g} s in {wall:.1f} s: "
                  f"{rates[workers]:.2f} runs/s", flush=True)
    print(f"2 workers / 1 worker: {rates[2] / rates[1]:.2f}x")


if __name__ == "__main__":
    main()
