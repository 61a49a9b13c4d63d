"""Helpers shared by the test tiers."""

import subprocess
import sys
import time

import numpy as np

from bridges.common import free_port  # noqa: F401  (re-exported for the tests)


def load_results(path):
    """(columns, {column: array}, data) of a results.csv."""
    cols = open(path).readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return cols, {c: data[:, i] for i, c in enumerate(cols)}, data


def start_server(args, timeout=60.0):
    """Start `formation serve ...` in a subprocess; return it once it printed 'ready'."""
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "serve", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + timeout
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.strip() == "ready":
            return proc
        if time.monotonic() > deadline:
            break
    proc.kill()
    raise RuntimeError("server did not start: " + "".join(lines))


def stop_server(proc):
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def valgrind_errors(stderr: str) -> list[str]:
    """The reports of invalid accesses (read, write, free) in valgrind's output, one text each."""
    blocks, cur = [], []
    for ln in stderr.splitlines():
        body = ln.split("== ", 1)[-1] if ln.startswith("==") else None
        if body is None or not body.strip():
            if cur:
                blocks.append("\n".join(cur))
            cur = []
            continue
        if cur or any(k in body for k in ("Invalid read", "Invalid write", "Invalid free", "Mismatched free")):
            cur.append(body)
    if cur:
        blocks.append("\n".join(cur))
    return blocks

