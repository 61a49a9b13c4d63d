"""A single FMU the way fmpy users run it: `formation run X.fmu` beside `fmpy simulate X.fmu`,
and `formation_cosim.simulate_fmu` beside `fmpy.simulate_fmu`, with the same options (stop time,
output interval, a start value), alternated in one run. Prints the medians, their ratio, and
whether the numbers are the same (every output both write, to the last bit).

    python benchmarks/bench_single_fmu.py [--rounds 5] [--stop 10]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import fmpy  # noqa: E402

import formation_cosim as fc  # noqa: E402
from orchestrator.run.runner import ensure_fmus  # noqa: E402

START = {"torque.tau_v": 1.0}


def timed(cmd) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    return time.perf_counter() - t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--stop", type=float, default=10.0)
    a = ap.parse_args(argv)
    fmu = ensure_fmus() / "RobotPlant.fmu"
    work = Path(tempfile.mkdtemp(prefix="bench_single_"))
    ours_cmd = [sys.executable, "-m", "orchestrator.cli", "run", str(fmu), "--stop", str(a.stop), "--step", "0.01",
                "--set", "torque.tau_v=1.0", "--out", str(work / "ours"), "--no-figures", "-q"]
    fmpy_cmd = [sys.executable, "-m", "fmpy.cli", "simulate", str(fmu), "--stop-time", str(a.stop),
                "--output-interval", "0.01", "--start-values", "torque.tau_v", "1.0", "--output-file",
                str(work / "fmpy.csv")]
    cli = {"formation run": [], "fmpy simulate": []}
    api = {"formation_cosim.simulate_fmu": [], "fmpy.simulate_fmu": []}
    for _ in range(a.rounds):
        cli["formation run"].append(timed(ours_cmd))
        cli["fmpy simulate"].append(timed(fmpy_cmd))
        t = time.perf_counter()
        ours = fc.simulate_fmu(fmu, stop_time=a.stop, start_values=START, output_interval=0.01)
        api["formation_cosim.simulate_fmu"].append(time.perf_counter() - t)
        t = time.perf_counter()
        ref = fmpy.simulate_fmu(str(fmu), stop_time=a.stop, start_values=START, output_interval=0.01)
        api["fmpy.simulate_fmu"].append(time.perf_counter() - t)
    csv_ours = np.genfromtxt(work / "ours" / "RobotPlant" / "results.csv", delimiter=",", names=True)
    csv_fmpy = np.genfromtxt(work / "fmpy.csv", delimiter=",", names=True)
    same_csv = [n for n in csv_fmpy.dtype.names if n != "time"]
    csv_equal = all(np.array_equal(csv_ours["RobotPlant" + n], csv_fmpy[n]) for n in same_csv)
    same_api = [n for n in ref.dtype.names if n in ours.dtype.names]
    api_equal = all(np.array_equal(ours[n], ref[n]) for n in same_api)
    print(f"RobotPlant.fmu, {a.stop:g} s at 0.01 s, torque.tau_v = 1.0, {a.rounds} rounds alternated (median)")
    for title, pair, equal, n in (("command line", cli, csv_equal, len(same_csv)),
                                  ("Python", api, api_equal, len(same_api) - 1)):
        (na, xa), (nb, xb) = pair.items()
        ma, mb = float(np.median(xa)), float(np.median(xb))
        print(f"  {title}: {na} {ma:6.3f} s, {nb} {mb:6.3f} s: x{ma / mb:5.2f}; "
              f"the {n} outputs both write {'identical' if equal else 'DIFFERENT'}")
    return 0 if csv_equal and api_equal else 1


if __name__ == "__main__":
    sys.exit(main())
