"""Zenoh bridge benchmark: raw round trip, per-step cost of a remote component, real-time jitter.

    python benchmarks/bench_zenoh.py [--pace-seconds 60]

1. raw Zenoh query/reply round trip between two peers on loopback (one process);
2. the leader's controller-observer served over Zenoh (in-process server, its own session) vs
   the same FMU local, in the leader pair (cart, plant, controller), 3000 steps: per-step cost;
3. real-time pacing of the master at 100 Hz over --pace-seconds s with the controller served:
   step jitter p50/p99/max and overruns.
"""

from __future__ import annotations

import argparse
import struct
import time

import numpy as np
import zenoh

from bridges.common import free_port
from bridges.zenoh import ZenohRemote, ZenohServer, zenoh_config
from orchestrator.core.component import LocalFMU
from orchestrator.core.master import Master
from orchestrator.core.system import ComponentSpec
from orchestrator.formation import leader_pair_system
from orchestrator.runner import ensure_fmus


def raw_rtt(n=5000):
    p1, p2 = free_port(), free_port()
    srv = zenoh.open(zenoh_config([f"tcp/127.0.0.1:{p1}"]))
    q = srv.declare_queryable("bench/rtt", lambda q: q.reply(q.key_expr, q.payload.to_bytes()))
    cli = zenoh.open(zenoh_config([f"tcp/127.0.0.1:{p2}"], [f"tcp/127.0.0.1:{p1}"]))
    time.sleep(0.3)
    qr = cli.declare_querier("bench/rtt", timeout=1.0)
    payload = struct.pack("<34x12d", *range(12))
    lat = []
    for _ in range(n):
        t = time.perf_counter()
        for _r in qr.get(payload=payload):
            pass
        lat.append(time.perf_counter() - t)
    q.undeclare()
    cli.close()
    srv.close()
    return np.array(lat)


def pair_run(fmu_dir, remote: bool, steps=3000, realtime=None):
    s = leader_pair_system(fmu_dir, {"init.x": -0.3, "init.y": 0.2})
    comps = {n: LocalFMU(n, c.source) for n, c in s.components.items()}
    server = None
    if remote:
        port = free_port()
        server = ZenohServer({"ctrl": comps["ctrl"]}, system="bench", listen=[f"tcp/127.0.0.1:{port}"])
        spec = ComponentSpec("ctrl", "", {}, {"transport": "zenoh", "connect": f"tcp/127.0.0.1:{port}"})
        comps["ctrl"] = ZenohRemote("ctrl", spec, "bench")
    m = Master(s, comps, 0.01, 0.0, steps * 0.01, record=[("plant", "pose.x")], realtime=realtime)
    m.setup()
    res = m.run()
    m.terminate()
    if server:
        server.close()
    if res.error:
        raise res.error
    return res


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--pace-seconds", type=float, default=60.0)
    args = ap.parse_args()
    fmu_dir = ensure_fmus()
    lat = raw_rtt()
    print("raw Zenoh query/reply round trip, loopback, 12 float64 payload, 5000 queries")
    print(f"  p50 {np.percentile(lat, 50) * 1e6:7.1f} us  p99 {np.percentile(lat, 99) * 1e6:7.1f} us  "
          f"max {lat.max() * 1e6:7.1f} us")
    local = pair_run(fmu_dir, False)
    remote = pair_run(fmu_dir, True)
    d = (remote.wall_time - local.wall_time) / 3000
    calls = remote.stats["remote"]["ctrl"]["sent"] / 3000
    print("leader pair (cart, plant, controller-observer), 3000 steps")
    print(f"  all local            : {local.wall_time * 1e3 / 3000:7.3f} ms/step")
    print(f"  controller over Zenoh: {remote.wall_time * 1e3 / 3000:7.3f} ms/step "
          f"(+{d * 1e6:6.1f} us/step, {calls:.2f} round trips/step)")
    print(f"  added cost per step / raw round trip (p50): {d / np.percentile(lat, 50):5.2f}")
    assert np.array_equal(local.data, remote.data)
    print("  results identical: yes")
    steps = int(args.pace_seconds * 100)
    paced = pair_run(fmu_dir, True, steps=steps, realtime=1.0)
    rt = paced.stats["realtime"]
    print(f"real-time pacing at 100 Hz over {args.pace_seconds:g} s, controller over Zenoh")
    print(f"  wall {paced.wall_time:7.2f} s, overruns {rt['overruns']}, jitter p50 {rt['jitter_p50_s'] * 1e6:7.1f} us"
          f"  p99 {rt['jitter_p99_s'] * 1e6:7.1f} us  max {rt['jitter_max_s'] * 1e6:7.1f} us")


if __name__ == "__main__":
    main()
