"""CAN bridge benchmark: raw frame round trip and the per-step cost of a CAN remote component.

    python benchmarks/bench_can.py [--interface virtual --channel bench]

1. raw round trip on the bus: one frame out, an echo node answers one frame (2000 times);
2. the leader pair (cart, plant, controller-observer), 3000 steps, all local vs the controller
   as a CAN node (lockstep, used signals) on the same bus: per-step cost, frames per step.
For udp_multicast run it inside a network namespace with multicast on its loopback.
"""

from __future__ import annotations

import argparse
import threading
import time

import can
import numpy as np

from bridges.can import CanNode, CanServer, layout_for, open_bus
from bridges.common import HostedComponent
from cosim_core.component import LocalFMU
from cosim_core.master import Master
from cosim_core.system import ComponentSpec
from orchestrator.model.formation import leader_pair_system
from orchestrator.run.runner import ensure_fmus


def raw_rtt(interface, channel, n=2000, k_out=1, k_back=1):
    """Round trips of a burst: k_out frames out, an echo node (a thread with its own bus)
    answers the last of them with k_back frames; the time until the last answer is in."""
    a, b = open_bus(interface, channel), open_bus(interface, channel)
    stop = threading.Event()

    def echo():
        while not stop.is_set():
            m = b.recv(timeout=0.1)
            if m is not None and m.arbitration_id == 0x10 and m.data[0] == k_out - 1:
                for j in range(k_back):
                    b.send(can.Message(arbitration_id=0x11, data=bytes([j]) + m.data[1:], is_extended_id=False))

    th = threading.Thread(target=echo, daemon=True)
    th.start()
    lat = []
    for i in range(n):
        t = time.perf_counter()
        for j in range(k_out):
            a.send(can.Message(arbitration_id=0x10, data=bytes([j]) + (i % 2**56).to_bytes(7, "little"),
                               is_extended_id=False))
        got = 0
        while got < k_back:
            m = a.recv(timeout=1.0)
            if m is None:
                raise RuntimeError("no echo")
            if m.arbitration_id == 0x11:
                got += 1
        lat.append(time.perf_counter() - t)
    stop.set()
    th.join()
    a.shutdown()
    b.shutdown()
    return np.array(lat)


_PLAN: dict = {}  # the served controller's inputs and outputs, as the master plans them


def pair(fmu_dir, interface, channel, remote):
    from bridges.can import CanRemote

    s = leader_pair_system(fmu_dir, {"init.x": -0.3, "init.y": 0.2})
    comps = {n: LocalFMU(n, c.source) for n, c in s.components.items()}
    server = None
    m = Master(s, comps, 0.01, 0.0, 30.0, record=[("plant", "pose.x")])
    if remote:
        served = LocalFMU("ctrl", s.components["ctrl"].source)
        bus = open_bus(interface, channel)
        lay = layout_for(served.variables, 0x100, m.inputs["ctrl"], m.outputs["ctrl"])
        _PLAN.update(inputs=m.inputs["ctrl"], outputs=m.outputs["ctrl"])
        server = CanServer([CanNode(HostedComponent("ctrl", served), lay, bus,
                                    parameters=s.components["ctrl"].parameters)], bus)
        spec = ComponentSpec("ctrl", s.components["ctrl"].source, {},
                             {"transport": "can", "interface": interface, "channel": channel, "signals": "used"})
        comps["ctrl"] = CanRemote("ctrl", spec)
        m = Master(s, comps, 0.01, 0.0, 30.0, record=[("plant", "pose.x")])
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
    ap.add_argument("--interface", default="virtual")
    ap.add_argument("--channel", default="bench")
    args = ap.parse_args()
    fmu_dir = ensure_fmus()
    lat = raw_rtt(args.interface, args.channel)
    print(f"raw frame round trip on {args.interface}:{args.channel} (2000 frames, echo node in a thread)")
    print(f"  p50 {np.percentile(lat, 50) * 1e6:7.1f} us  p99 {np.percentile(lat, 99) * 1e6:7.1f} us  "
          f"max {lat.max() * 1e6:7.1f} us")
    loc = pair(fmu_dir, args.interface, args.channel, False)
    rem = pair(fmu_dir, args.interface, args.channel, True)
    rem_plan = _PLAN
    st = rem.stats["remote"]["ctrl"]
    frames = (st["sent"]) / rem.steps
    added = (rem.wall_time - loc.wall_time) / 3000
    print("leader pair (cart, plant, controller-observer), 3000 steps")
    print(f"  all local          : {loc.wall_time * 1e3 / 3000:7.3f} ms/step")
    print(f"  controller on CAN  : {rem.wall_time * 1e3 / 3000:7.3f} ms/step "
          f"(+{added * 1e6:7.1f} us/step, {frames:.1f} frames sent/step, "
          f"{st['exchanges'] / rem.steps:.2f} exchanges/step)")
    # what one exchange moves: the input frames and the command out; the output frames and
    # the status back (the layout of the served controller)
    lay = layout_for(LocalFMU("ctrl", leader_pair_system(fmu_dir, {}).components["ctrl"].source).variables, 0x100,
                     rem_plan["inputs"], rem_plan["outputs"])
    k_out, k_back = round(frames), lay.out_frames() + 1
    burst = raw_rtt(args.interface, args.channel, k_out=k_out, k_back=k_back)
    print(f"  added cost per step / raw frame round trip (p50): {added / np.percentile(lat, 50):5.2f}")
    print(f"  raw exchange of the same frames ({k_out} out, {k_back} back, p50 "
          f"{np.percentile(burst, 50) * 1e6:6.1f} us): added cost / it {added / np.percentile(burst, 50):5.2f}")
    print(f"  largest |x_CAN - x_local| : {np.abs(rem.data[:, 1] - loc.data[:, 1]).max():.2e} m")


if __name__ == "__main__":
    main()
