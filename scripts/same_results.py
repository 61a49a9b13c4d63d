"""The seven shipped scenarios' results.csv, byte for byte: this checkout with 1, 2 and 3
worker processes, and (``--before REV``) the code of an older git revision the same way.

    python scripts/same_results.py [--before REV] [--processes 1,2,3] [--stop S] [--out DIR]

Each revision runs in a process of its own (a git worktree for REV, with its own FMUs). The
script prints, per scenario and process count, whether the file equals the 1-process file of
this checkout and REV's file, and exits 1 if any differs. The full run takes about 10 min with
1 and 2 processes on 2 cores; 3 processes on 2 cores take 3-4 min per scenario.
CI runs the short version: tests/cosim/test_partition.py.
"""

from __future__ import annotations

import argparse
import filecmp
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_RUN = """
import dataclasses, sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
try:
    from orchestrator.model.scenario import load_scenario, shipped_scenarios
    from orchestrator.run.runner import run_scenario
except ImportError:  # a revision before the application's folders
    from orchestrator.scenario import load_scenario, shipped_scenarios
    from orchestrator.runner import run_scenario


def main():
    out, counts, stop = Path(sys.argv[2]), [int(n) for n in sys.argv[3].split(",")], sys.argv[4]
    for n in counts:
        for p in shipped_scenarios():
            sc = load_scenario(p)
            run = dataclasses.replace(sc.run, processes=n, **({"stop": float(stop)} if stop != "-" else {}))
            run_scenario(dataclasses.replace(sc, run=run), out / str(n) / p.stem, None, make_figures=False)
            print(n, p.stem, flush=True)


if __name__ == "__main__":
    main()
"""


def run_tree(tree: Path, out: Path, counts: str, stop: str) -> None:
    script = out.parent / f"run_{out.name}.py"
    script.write_text(_RUN)
    subprocess.run([sys.executable, str(script), str(tree), str(out), counts, stop], check=True, cwd=tree)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--before", metavar="REV", help="also run the code of this git revision and compare")
    ap.add_argument("--processes", default="1,2,3", help="worker process counts (default 1,2,3)")
    ap.add_argument("--stop", type=float, help="stop time of every scenario (default: each scenario's)")
    ap.add_argument("--out", help="keep the results here (default: a temporary folder)")
    args = ap.parse_args()
    work = Path(args.out or tempfile.mkdtemp(prefix="same_results_"))
    work.mkdir(parents=True, exist_ok=True)
    stop = "-" if args.stop is None else repr(args.stop)
    run_tree(ROOT, work / "after", args.processes, stop)
    if args.before:
        tree = work / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), args.before], check=True,
                       capture_output=True)
        try:
            run_tree(tree, work / "before", args.processes, stop)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], capture_output=True)
    counts = args.processes.split(",")
    bad = 0
    for n in counts:
        for one in sorted((work / "after" / counts[0]).iterdir()):
            f = work / "after" / n / one.name / "results.csv"
            same = filecmp.cmp(one / "results.csv", f, shallow=False)
            line = f"{one.name:<20} {n} process(es): {'=' if same else 'DIFFERENT'} {counts[0]} process(es)"
            if args.before:
                was = filecmp.cmp(work / "before" / n / one.name / "results.csv", f, shallow=False)
                line += f", {'=' if was else 'DIFFERENT from'} {args.before}"
                bad += not was
            bad += not same
            rows = sum(1 for _ in f.open()) - 1
            print(f"{line} ({rows} rows)")
    print("all identical" if not bad else f"{bad} differ", f"(results in {work})")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
