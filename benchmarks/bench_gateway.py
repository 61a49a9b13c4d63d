"""Cost per step of a CAN component reached over the Zenoh/CAN gateway, measured in one run:
covert case 2 with F1's controller-observer as a CAN node, directly on a python-can virtual
bus and through the gateway (bus -> Zenoh on loopback -> can.Bus(interface="zenoh")), against
the all-local run; and the raw round trip of one Zenoh sample through a gateway and back.

    python benchmarks/bench_gateway.py [--duration 20]
"""

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def raw_rtt(port, n=2000):
    """Round trip: a frame sent on the remote bus, echoed by a node on the rig, back."""
    import can

    from bridges.gateway import CanGateway
    from tests.bridges.test_can import channel

    chan = channel()
    rig = can.Bus(interface="virtual", channel=chan)
    gw = CanGateway(rig, "bench/can0", listen=[f"tcp/127.0.0.1:{port}"])
    echo = can.Bus(interface="virtual", channel=chan)
    remote = can.Bus(interface="zenoh", channel=f"bench/can0@tcp/127.0.0.1:{port}")
    time.sleep(0.5)
    rtts = []
    try:
        for i in range(n):
            t0 = time.perf_counter()
            remote.send(can.Message(arbitration_id=0x123, data=i.to_bytes(4, "little"), is_extended_id=False))
            m = echo.recv(1.0)
            echo.send(can.Message(arbitration_id=0x124, data=m.data, is_extended_id=False))
            back = remote.recv(1.0)
            assert back is not None and bytes(back.data) == i.to_bytes(4, "little")
            rtts.append(time.perf_counter() - t0)
    finally:
        remote.shutdown()
        gw.close()
        echo.shutdown()
        rig.shutdown()
    return statistics.median(rtts)


def main():
    from orchestrator.runner import ensure_fmus, run_scenario
    from tests.bridges.test_can import channel, covert2, serve_f1_ctrl
    from tests.helpers import free_port

    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--fmus")
    args = ap.parse_args()
    fmu_dir = ensure_fmus(args.fmus)
    import tempfile

    import can

    from bridges.gateway import CanGateway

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
        chan, port = channel(), free_port()
        server, _ = serve_f1_ctrl(fmu_dir, "virtual", chan, args.duration)
        rig = can.Bus(interface="virtual", channel=chan)
        gw = CanGateway(rig, "rig1/can0", listen=[f"tcp/127.0.0.1:{port}"])
        try:
            t0 = time.perf_counter()
            run_scenario(covert2(args.duration, {"f1.ctrl": {"transport": "can", "interface": "zenoh", "timeout": 2.0,
                                                             "channel": f"rig1/can0@tcp/127.0.0.1:{port}",
                                                             "signals": "used"}}),
                         Path(td) / "gw", fmu_dir, make_figures=False)
            walls["gateway"] = time.perf_counter() - t0
        finally:
            gw.close()
            rig.shutdown()
            server.close()
    rtt = raw_rtt(free_port())
    can_step = (walls["can"] - walls["local"]) / steps
    gw_step = (walls["gateway"] - walls["local"]) / steps
    print(f"covert case 2, {args.duration:g} s simulated ({steps} steps), F1's controller as a CAN node:")
    print(f"  all local {walls['local']:.2f} s; virtual CAN bus {walls['can']:.2f} s (+{can_step * 1e6:.0f} us/step); "
          f"over the gateway {walls['gateway']:.2f} s (+{gw_step * 1e6:.0f} us/step)")
    print(f"  raw round trip of one frame through the gateway and back: {rtt * 1e6:.0f} us (median of 2000)")
    print(f"  gateway step / raw round trip: {gw_step / rtt:.2f}; gateway step / CAN step: {gw_step / can_step:.2f}")


if __name__ == "__main__":
    main()
