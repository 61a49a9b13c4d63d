"""Cost per step of a CAN component reached over the Zenoh/CAN gateway, measured in one run:
covert case 2 with F1's controller-observer as a CAN node, directly on a python-can virtual
bus in this process and through the gateway to a rig process (its virtual bus, the node and the
gateway; Zenoh on loopback; here can.Bus(interface="zenoh")), against the all-local run; and
the raw round trip of one frame through that gateway, echoed on the rig's bus, and back.

    python benchmarks/bench_gateway.py [--duration 20]
"""

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def rig(port, duration, fmus):
    """The rig, in its own process as on another machine: a virtual bus with F1's
    controller-observer as a CAN node, an echo node (0x700 -> 0x701) and the gateway on
    ``port``; prints ``ready`` and serves until its stdin closes."""
    import can

    from bridges.gateway import CanGateway
    from orchestrator.run.runner import ensure_fmus
    from tests.bridges.test_can import channel, serve_f1_ctrl

    chan = channel()
    server, _ = serve_f1_ctrl(ensure_fmus(fmus), "virtual", chan, duration)
    echo = can.Bus(interface="virtual", channel=chan, can_filters=[{"can_id": 0x700, "can_mask": 0x7FF}])
    notifier = can.Notifier(echo, [lambda m: echo.send(can.Message(arbitration_id=0x701, data=m.data,
                                                                   is_extended_id=False))])
    bus = can.Bus(interface="virtual", channel=chan)
    gw = CanGateway(bus, "rig1/can0", listen=[f"tcp/127.0.0.1:{port}"])
    print("ready", flush=True)
    sys.stdin.read()
    gw.close()
    notifier.stop()
    for b in (bus, echo):
        b.shutdown()
    server.close()


def raw_rtt(port, n=2000):
    """Round trip: a frame sent on the remote bus, echoed by a node on the rig, back."""
    import can

    remote = can.Bus(interface="zenoh", channel=f"rig1/can0@tcp/127.0.0.1:{port}",
                     can_filters=[{"can_id": 0x701, "can_mask": 0x7FF}])
    time.sleep(0.5)
    rtts = []
    try:
        for i in range(n):
            t0 = time.perf_counter()
            remote.send(can.Message(arbitration_id=0x700, data=i.to_bytes(4, "little"), is_extended_id=False))
            back = remote.recv(1.0)
            assert back is not None and bytes(back.data) == i.to_bytes(4, "little")
            rtts.append(time.perf_counter() - t0)
    finally:
        remote.shutdown()
    return statistics.median(rtts)


def main():
    from orchestrator.run.runner import ensure_fmus, run_scenario
    from tests.bridges.test_can import channel, covert2, serve_f1_ctrl
    from tests.helpers import free_port

    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--fmus")
    ap.add_argument("--rig", type=int, help=argparse.SUPPRESS)  # the rig process, on this port
    args = ap.parse_args()
    if args.rig:
        return rig(args.rig, args.duration, args.fmus)
    fmu_dir = ensure_fmus(args.fmus)
    import tempfile


    steps = int(round(args.duration / 0.01))
    walls = {}
    with tempfile.TemporaryDirectory() as td:
        t0 = time.perf_counter()
        run_scenario(covert2(args.duration), Path(td) / "local", fmu_dir, make_figures=False)
        walls["local"] = time.perf_counter() - t0
        chan = channel()
        server, _ = serve_f1_ctrl(fmu_dir, "virtual", chan, args.duration)
        try:
            t0 = time.perf_counter()
            run_scenario(covert2(args.duration, {"f1.ctrl": {"transport": "can", "interface": "virtual",
                                                             "channel": chan, "signals": "used"}}),
                         Path(td) / "can", fmu_dir, make_figures=False)
            walls["can"] = time.perf_counter() - t0
        finally:
            server.close()
        port = free_port()
        rig_proc = subprocess.Popen([sys.executable, __file__, "--rig", str(port), "--duration", str(args.duration),
                                     "--fmus", str(fmu_dir)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        try:
            assert rig_proc.stdout.readline().strip() == "ready"
            t0 = time.perf_counter()
            run_scenario(covert2(args.duration, {"f1.ctrl": {"transport": "can", "interface": "zenoh", "timeout": 2.0,
                                                             "channel": f"rig1/can0@tcp/127.0.0.1:{port}",
                                                             "signals": "used"}}),
                         Path(td) / "gw", fmu_dir, make_figures=False)
            walls["gateway"] = time.perf_counter() - t0
            rtt = raw_rtt(port)
        finally:
            rig_proc.stdin.close()
            rig_proc.wait(timeout=30)
    can_step = (walls["can"] - walls["local"]) / steps
    gw_step = (walls["gateway"] - walls["local"]) / steps
    print(f"covert case 2, {args.duration:g} s simulated ({steps} steps), F1's controller as a CAN node:")
    print(f"  all local {walls['local']:.2f} s; virtual CAN bus {walls['can']:.2f} s (+{can_step * 1e6:.0f} us/step); "
          f"over the gateway {walls['gateway']:.2f} s (+{gw_step * 1e6:.0f} us/step)")
    print(f"  raw round trip of one frame through the gateway and back: {rtt * 1e6:.0f} us (median of 2000)")
    print(f"  gateway step / raw round trip: {gw_step / rtt:.2f}; gateway step / CAN step: {gw_step / can_step:.2f}")


if __name__ == "__main__":
    main()
