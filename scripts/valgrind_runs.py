"""valgrind memcheck on one local and one Zenoh `formation run` (PYTHONMALLOC=malloc, so
valgrind sees Python's allocations): prints the invalid accesses found in each (reads or
writes of freed or unallocated memory, invalid frees) and exits 1 if any.

    python scripts/valgrind_runs.py [--stop 0.5] [--fmus DIR]

Ignored: the loader's word-wise strncmp past an rpath string (glibc ld.so ``is_dst``, a known
valgrind false positive). Reported but not counted: reads of uninitialised values.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.helpers import free_port, valgrind_errors  # noqa: E402


def run(cmd, env):
    t0 = time.monotonic()
    p = subprocess.run(["valgrind", "--leak-check=no", "--trace-children=no", *cmd], env=env, capture_output=True,
                       text=True)
    out = p.stdout + "".join(ln + "\n" for ln in p.stderr.splitlines() if not ln.startswith("=="))
    errors = [b for b in valgrind_errors(p.stderr) if "is_dst (dl-load.c" not in b]
    uninit = p.stderr.count("uninitialised value")
    return p.returncode, errors, uninit, time.monotonic() - t0, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--stop", type=float, default=0.5)
    ap.add_argument("--fmus")
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="formation_vg_"))
    fmus = ["--fmus", args.fmus] if args.fmus else []
    env = dict(os.environ, PYTHONMALLOC="malloc")
    port = free_port()
    (work / "local.toml").write_text(f'name = "local"\n[run]\nstop = {args.stop}\n')
    (work / "zenoh.toml").write_text(
        f'name = "zenoh"\n[run]\nstop = {args.stop}\n[remote."leader.ctrl"]\ntransport = "zenoh"\n'
        f'connect = "tcp/127.0.0.1:{port}"\ntimeout = 30.0\n')
    server = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "serve", "--zenoh", "--listen",
                               f"tcp/127.0.0.1:{port}", "--system", "zenoh", *fmus, "leader.ctrl=LeaderController"],
                              stdout=subprocess.PIPE, text=True)
    for line in server.stdout:
        if line.strip() == "ready":
            break
    bad = 0
    try:
        for name in ("local", "zenoh"):
            rc, errors, uninit, secs, out = run([sys.executable, "-m", "orchestrator.cli", "run",
                                                 str(work / f"{name}.toml"), "--out", str(work / "out"), *fmus], env)
            print(f"{name}: exit {rc} in {secs:.0f} s under valgrind; invalid accesses: {len(errors)}; "
                  f"uninitialised-value reports: {uninit}")
            for e in errors[:3]:
                print("  " + e.replace("\n", "\n  "))
            if rc != 0:
                print("  " + "\n  ".join(out.strip().splitlines()[-3:]))
            bad += rc != 0 or bool(errors)
    finally:
        server.send_signal(signal.SIGTERM)
        server.wait(timeout=30)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
