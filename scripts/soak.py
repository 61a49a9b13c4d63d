"""Soak: many consecutive `formation run` processes, half of them with the leader's
controller-observer served over Zenoh by one `formation serve` process; then SIGINT and
SIGTERM at random instants of longer runs. Prints one line per kind and exits 1 if any run
exited otherwise than expected (0; 130 for SIGINT, 143 for SIGTERM, with results, metadata,
summary and report of what was computed).

    python scripts/soak.py --runs 200 --signals 10      # the full soak (about 40 min on 2 cores)
    python scripts/soak.py --runs 6 --signals 2         # what the test suite runs
"""

from __future__ import annotations

import argparse
import collections
import json
import random
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def formation(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "orchestrator.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, **kw)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--signals", type=int, default=10, help="SIGINT and SIGTERM trials each")
    ap.add_argument("--stop", type=float, default=2.0, help="simulated seconds of a soak run")
    ap.add_argument("--fmus", help="folder of built FMUs (default: the cache)")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    work = Path(tempfile.mkdtemp(prefix="formation_soak_"))
    fmus = ["--fmus", args.fmus] if args.fmus else []
    port = free_port()
    server = formation("serve", "--zenoh", "--listen", f"tcp/127.0.0.1:{port}", "--system", "soak_zenoh", *fmus,
                       "leader.ctrl=LeaderController")
    for line in server.stdout:
        if line.strip() == "ready":
            break
    (work / "soak_local.toml").write_text(f'name = "soak_local"\n[run]\nstop = {args.stop}\n')
    (work / "soak_zenoh.toml").write_text(
        f'name = "soak_zenoh"\n[run]\nstop = {args.stop}\n[remote."leader.ctrl"]\ntransport = "zenoh"\n'
        f'connect = "tcp/127.0.0.1:{port}"\ntimeout = 5.0\n')
    codes, failed = collections.Counter(), []
    try:
        t0 = time.monotonic()
        for i in range(args.runs):
            sc = work / ("soak_zenoh.toml" if i % 2 else "soak_local.toml")
            p = formation("run", str(sc), "--out", str(work / f"run{i}"), *fmus)
            out, _ = p.communicate(timeout=600)
            codes[(sc.stem, p.returncode)] += 1
            if p.returncode != 0:
                failed.append((i, sc.stem, p.returncode, out[-500:]))
        print(f"runs: {args.runs} in {time.monotonic() - t0:.0f} s; exit codes: "
              + ", ".join(f"{k[0]} {k[1]}: {n}" for k, n in sorted(codes.items())))
    finally:
        server.send_signal(signal.SIGTERM)
        server.wait(timeout=30)
    (work / "soak_long.toml").write_text('name = "soak_long"\n[run]\nstop = 400.0\n')
    sig_results = collections.Counter()
    for sig, want in ((signal.SIGINT, 130), (signal.SIGTERM, 143)):
        for j in range(args.signals):
            out_dir = work / f"sig{sig}_{j}"
            p = formation("run", str(work / "soak_long.toml"), "--out", str(out_dir), *fmus, start_new_session=True)
            time.sleep(rng.uniform(1.5, 8.0))  # from FMU setup to well into the run
            p.send_signal(sig)
            out, _ = p.communicate(timeout=120)
            d = out_dir / "soak_long"
            kept = all((d / f).is_file() for f in ("results.csv", "metadata.json", "summary.json")) and \
                (out_dir / "report.md").is_file()
            meta = json.loads((d / "metadata.json").read_text()) if (d / "metadata.json").is_file() else {}
            rows = len((d / "results.csv").read_text().splitlines()) - 1 if (d / "results.csv").is_file() else 0
            good = p.returncode == want and kept and meta.get("status") == "interrupted" and rows > 1
            sig_results[(signal.Signals(sig).name, good)] += 1
            if not good:
                failed.append((f"{signal.Signals(sig).name} #{j}", p.returncode, kept, meta.get("status"), rows,
                               out[-500:]))
    print("signals: " + ", ".join(f"{k[0]} {'ok' if k[1] else 'BAD'}: {n}" for k, n in sorted(sig_results.items())))
    for f in failed:
        print("FAILED:", f)
    print(f"work folder: {work}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
