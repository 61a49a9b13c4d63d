"""Zenoh bridge benchmark: raw round trip, per-step cost of a remote component, real-time jitter.

    python benchmarks/bench_zenoh.py [--pace-seconds 60]

The server runs in a process of its own, as it is deployed (``formation serve`` on another
process or machine); the figures of an in-process server (one interpreter for both ends) are
printed too.

1. raw Zenoh query/reply round trip between two peers on loopback, the answering peer in
   another process (and in the same one);
2. the leader's controller-observer served over Zenoh vs the same FMU local, in the leader
   pair (cart, plant, controller), 3000 steps: per-step cost, pipelined (the server answers
   with the outputs at t and steps after answering) and not;
3. real-time pacing of the master at 100 Hz over --pace-seconds s with the controller served:
   step jitter p50/p99/max and overruns.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import struct
import time

import numpy as np
import zenoh

from bridges.common import free_port
from bridges.zenoh import ZenohRemote, ZenohServer, zenoh_config
from cosim_core.component import LocalFMU
from cosim_core.master import Master
from cosim_core.system import ComponentSpec
from orchestrator.model.formation import leader_pair_system
from orchestrator.run.runner import ensure_fmus


def _echo_peer(port, ready, stop):
    srv = zenoh.open(zenoh_config([f"tcp/127.0.0.1:{port}"]))
    q = srv.declare_queryable("bench/rtt", lambda q: q.reply(q.key_expr, q.payload.to_bytes()))
    ready.set()
    stop.wait()
    q.undeclare()
    srv.close()


def _serve_ctrl(port, ready, stop):
    fmu_dir = ensure_fmus()
    s = leader_pair_system(fmu_dir, {"init.x": -0.3, "init.y": 0.2})
    server = ZenohServer({"ctrl": LocalFMU("ctrl", s.components["ctrl"].source)}, system="bench",
                         listen=[f"tcp/127.0.0.1:{port}"])
    ready.set()
    stop.wait()
    server.close()


class _Child:
    """A spawned process running ``target(port, ready, stop)`` until closed."""

    def __init__(self, target, port):
        ctx = mp.get_context("spawn")
        self.ready, self.stop = ctx.Event(), ctx.Event()
        self.proc = ctx.Process(target=target, args=(port, self.ready, self.stop), daemon=True)
        self.proc.start()
        if not self.ready.wait(60):
            raise RuntimeError("the child process did not start")

    def close(self):
        self.stop.set()
        self.proc.join(30)


def raw_rtt(n=5000, other_process=True):
    p1, p2 = free_port(), free_port()
    if other_process:
        child = _Child(_echo_peer, p1)
    else:
        srv = zenoh.open(zenoh_config([f"tcp/127.0.0.1:{p1}"]))
        q = srv.declare_queryable("bench/rtt", lambda q: q.reply(q.key_expr, q.payload.to_bytes()))
    cli = zenoh.open(zenoh_config([f"tcp/127.0.0.1:{p2}"], [f"tcp/127.0.0.1:{p1}"]))
    time.sleep(0.5)
    qr = cli.declare_querier("bench/rtt", timeout=1.0)
    payload = struct.pack("<34x12d", *range(12))
    for _ in range(200):  # warm-up
        for _r in qr.get(payload=payload):
            pass
    lat = []
    for _ in range(n):
        t = time.perf_counter()
        for _r in qr.get(payload=payload):
            pass
        lat.append(time.perf_counter() - t)
    cli.close()
    if other_process:
        child.close()
    else:
        q.undeclare()
        srv.close()
    return np.array(lat)


def pair_run(fmu_dir, remote: str | None, steps=3000, realtime=None, pipelined=True):
    """remote: None (all local), "process" (the controller served by another process) or
    "thread" (served by this process)."""
    s = leader_pair_system(fmu_dir, {"init.x": -0.3, "init.y": 0.2})
    comps = {n: LocalFMU(n, c.source) for n, c in s.components.items()}
    server = child = None
    if remote:
        port = free_port()
        if remote == "process":
            child = _Child(_serve_ctrl, port)
        else:
            server = ZenohServer({"ctrl": comps["ctrl"]}, system="bench", listen=[f"tcp/127.0.0.1:{port}"])
        spec = ComponentSpec("ctrl", "", {}, {"transport": "zenoh", "connect": f"tcp/127.0.0.1:{port}",
                                              "pipelined": pipelined})
        comps["ctrl"] = ZenohRemote("ctrl", spec, "bench")
    m = Master(s, comps, 0.01, 0.0, steps * 0.01, record=[("plant", "pose.x")], realtime=realtime)
    m.setup()
    res = m.run()
    m.terminate()
    if server:
        server.close()
    if child:
        child.close()
    if res.error:
        raise res.error
    return res


_BEFORE = """
import sys, time
sys.path.insert(0, sys.argv[1])
from benchmarks.bench_zenoh import pair_run
from pathlib import Path
res = pair_run(Path(sys.argv[2]), "process", pipelined=True)
print(res.wall_time, res.stats["remote"]["ctrl"]["sent"])
"""


def before_and_after(fmu_dir, rev: str, rounds: int = 3):
    """The per-step cost of the served controller with the code of ``rev`` (a git worktree)
    and with this checkout, alternated in one run; and what the checksums cost per step."""
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    tree = Path(tempfile.mkdtemp(prefix="bench_before_")) / "tree"
    subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", str(tree), rev], check=True,
                   capture_output=True)
    try:
        before, after = [], []
        for _ in range(rounds):
            out = subprocess.run([sys.executable, "-c", _BEFORE, str(tree), str(fmu_dir)], check=True,
                                 capture_output=True, text=True, cwd=tree).stdout.split()
            before.append(float(out[0]) / 3000)
            after.append(pair_run(fmu_dir, "process", pipelined=True).wall_time / 3000)
    finally:
        subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(tree)], capture_output=True)
    b, a = float(np.median(before)), float(np.median(after))
    print(f"{rev} against this checkout, served controller, pipelined, {rounds} rounds alternated")
    print(f"  before {b * 1e3:7.3f} ms/step, after {a * 1e3:7.3f} ms/step: x{a / b:5.3f} "
          f"({(a - b) * 1e6:+6.1f} us/step; rounds {', '.join(f'{x * 1e3:.3f}' for x in before)} / "
          f"{', '.join(f'{x * 1e3:.3f}' for x in after)} ms)")
    message_costs(a)


def message_costs(step_s: float, n: int = 20000):
    """What the checks of one exchange cost: the CRC-32C and the tag of the request and of the
    reply, each made once and checked once; and the key exchange of a setup."""
    from bridges.auth import Exchange, check, tag
    from bridges.integrity import crc32c
    from bridges.zenoh.protocol import EVAL_THEN_STEP, encode

    request = encode(EVAL_THEN_STEP, 0, 7, 7, 0.07, 0.01, [0.1] * 5)
    reply = encode(EVAL_THEN_STEP, 0, 7, 7, 0.07, 0.01, [0.1] * 12)
    key = bytes(range(32))
    t = time.perf_counter()
    for _ in range(n):
        crc32c(request), crc32c(request), crc32c(reply), crc32c(reply)
    crc = (time.perf_counter() - t) / n
    tq, tr = tag(key, request[:-20]), tag(key, reply[:-20])
    t = time.perf_counter()
    for _ in range(n):
        tag(key, request[:-20]), check(key, request[:-20], tq), tag(key, reply[:-20]), check(key, reply[:-20], tr)
    auth = (time.perf_counter() - t) / n
    t = time.perf_counter()
    for _ in range(200):
        m, s_ = Exchange(), Exchange()
        m.keys(s_.offer(), 7, master=True), s_.keys(m.offer(), 7, master=False)
    kx = (time.perf_counter() - t) / 200
    print(f"  the 4 CRC-32C of an exchange ({len(request)} + {len(reply)} bytes): {crc * 1e6:6.2f} us/step "
          f"({crc / step_s * 100:5.2f} % of a step)")
    print(f"  the 4 tags of an exchange (keyed BLAKE2b-128, made and checked): {auth * 1e6:6.2f} us/step "
          f"({auth / step_s * 100:5.2f} % of a step); the key exchange of a setup (both ends): {kx * 1e3:5.2f} ms once")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--pace-seconds", type=float, default=60.0)
    ap.add_argument("--before", metavar="REV", help="also time the served controller with the code of this git "
                                                    "revision, alternated with this checkout")
    args = ap.parse_args()
    fmu_dir = ensure_fmus()
    if args.before:
        before_and_after(fmu_dir, args.before)
    lat, lat_in = raw_rtt(), raw_rtt(other_process=False)
    rtt, rtt_in = np.percentile(lat, 50), np.percentile(lat_in, 50)
    print("raw Zenoh query/reply round trip, loopback, 12 float64 payload, 5000 queries")
    for label, x in (("answering peer in another process", lat), ("answering peer in this process   ", lat_in)):
        print(f"  {label}: p50 {np.percentile(x, 50) * 1e6:7.1f} us  p99 {np.percentile(x, 99) * 1e6:7.1f} us  "
              f"max {x.max() * 1e6:7.1f} us")
    local = pair_run(fmu_dir, None)
    print("leader pair (cart, plant, controller-observer), 3000 steps")
    print(f"  all local                                  : {local.wall_time * 1e3 / 3000:7.3f} ms/step")
    for label, where, pipe, ref in (("served by another process, pipelined", "process", True, rtt),
                                    ("served by another process, not pipel.", "process", False, rtt),
                                    ("served by this process, pipelined    ", "thread", True, rtt_in)):
        remote = pair_run(fmu_dir, where, pipelined=pipe)
        d = (remote.wall_time - local.wall_time) / 3000
        calls = remote.stats["remote"]["ctrl"]["sent"] / 3000
        print(f"  {label}: {remote.wall_time * 1e3 / 3000:7.3f} ms/step (+{d * 1e6:6.1f} us/step, "
              f"{calls:.2f} round trips/step, {d / ref:5.2f} x the raw round trip p50)")
        assert np.array_equal(local.data, remote.data)
    print("  results identical to the local run: yes (each)")
    steps = int(args.pace_seconds * 100)
    paced = pair_run(fmu_dir, "process", steps=steps, realtime=1.0)
    rt = paced.stats["realtime"]
    print(f"real-time pacing at 100 Hz over {args.pace_seconds:g} s, controller served by another process")
    print(f"  wall {paced.wall_time:7.2f} s, overruns {rt['overruns']}, jitter p50 {rt['jitter_p50_s'] * 1e6:7.1f} us"
          f"  p99 {rt['jitter_p99_s'] * 1e6:7.1f} us  max {rt['jitter_max_s'] * 1e6:7.1f} us")


if __name__ == "__main__":
    main()
