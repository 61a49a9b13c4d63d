"""The tests that start processes, VMs and networks, N times in a row on a loaded machine:
``FORMATION_TEST_LOAD`` keeps the cores busy with processes of each run (tests/conftest.py).

    python scripts/under_load.py [--times 5] [--load 2] [--workers 2] [pytest selection and options ...]

Default selection: the bridges tier (Zenoh, CAN, udp_multicast in network namespaces, the VM,
drives, the gateway), the process-starting tests of the cosim and robust tiers. Prints one
JSON line per repetition (passed, failed, wall time) and a summary; exit 0 when every
repetition passed.
"""

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SELECTION = ["tests/bridges", "tests/cosim/test_partition.py", "tests/cosim/test_campaign.py",
             "tests/robust/test_interrupt_outputs.py", "tests/robust/test_soak_and_disk.py",
             "tests/robust/test_fuzz_served.py", "tests/fmu/test_c_host.py"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--times", type=int, default=5)
    ap.add_argument("--load", type=int, default=os.cpu_count() or 2, help="busy processes during each run")
    ap.add_argument("--workers", type=int, default=2, help="pytest-xdist workers (0: none)")
    ap.add_argument("selection", nargs="*", help="pytest arguments (default: the process-starting tests)")
    a, extra = ap.parse_known_args(argv)  # pytest's own options (-k, -m, ...) pass through
    sel = (a.selection + extra) or SELECTION
    xdist = ["-n", str(a.workers), "--dist", "loadgroup"] if a.workers else []
    env = {**os.environ, "FORMATION_TEST_LOAD": str(a.load)}
    rows = []
    for i in range(1, a.times + 1):
        t0 = time.monotonic()
        p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *xdist, *sel],
                           capture_output=True, text=True, env=env, cwd=ROOT)
        tail = p.stdout.strip().splitlines()[-1] if p.stdout.strip() else p.stderr[-300:]
        counts = {k: int(n) for n, k in re.findall(r"(\d+) (passed|failed|error|skipped)", tail)}
        row = {"run": i, "exit": p.returncode, "wall_s": round(time.monotonic() - t0, 1), **counts,
               "failed_tests": re.findall(r"^FAILED (\S+)", p.stdout, re.M)}
        print(json.dumps(row), flush=True)
        if p.returncode:  # the failures in full, for the record
            log = Path(os.environ.get("TMPDIR", "/tmp")) / f"under_load_{i}.log"
            log.write_text(p.stdout + p.stderr)
            print(f"  failures of run {i}: {log}", flush=True)
        rows.append(row)
    ok = all(r["exit"] == 0 for r in rows)
    print(json.dumps({"ok": ok, "times": a.times, "load": a.load, "passed_runs": sum(r["exit"] == 0 for r in rows)}))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
