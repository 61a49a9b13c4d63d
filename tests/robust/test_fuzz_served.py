"""Property-based: random request sequences (Zenoh) and random frames (CAN) sent to a served
FMU never kill the server; it answers every request it can read, and a proper master is served
afterwards."""

import json
import time

import can
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bridges.auth import Exchange
from bridges.can import CanNode, layout_for
from bridges.common import HostedComponent
from bridges.zenoh import (
    DESCRIBE,
    EVAL,
    EXTRA,
    SETUP,
    STEP,
    TERMINATE,
    ZenohServer,
    decode,
    encode,
    zenoh_config,
)
from cosim_core.component import LocalFMU
from tests.helpers import HandMaster, free_port

KEY = "formation/fuzz/leader.ctrl/rpc"
SETUP_REQUEST = {"start": 0.0, "stop": 1.0, "parameters": {}, "inputs": ["y.x", "y.y"], "outputs": ["torque.tau_v"]}
# a setup with a key exchange offer (sent again by the fuzzer: a replay), and one without
SETUP_TEXT = json.dumps({**SETUP_REQUEST, "auth": Exchange().offer()})

request = st.tuples(
    st.sampled_from([DESCRIBE, SETUP, EVAL, STEP, TERMINATE, EXTRA, 6, 99]),
    st.sampled_from([0, 1, 2, 2**64 - 1]),  # session
    st.integers(0, 2**32 - 1),  # seq
    st.integers(0, 3),  # number of values
    st.sampled_from(["", SETUP_TEXT, json.dumps(SETUP_REQUEST), "{", '["alarm"]', "null", "\udcff"[:0] + "[1,2]"]),
    st.floats(allow_nan=True, allow_infinity=True),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.one_of(request, st.binary(max_size=80)), min_size=1, max_size=12))
def test_random_requests_never_kill_the_zenoh_server(fmu_dir, requests):
    port = free_port()
    server = ZenohServer({"leader.ctrl": LocalFMU("leader.ctrl", fmu_dir / "LeaderController.fmu")}, system="fuzz",
                         listen=[f"tcp/127.0.0.1:{port}"], lease=0.5)
    peer = zenoh.open(zenoh_config([f"tcp/127.0.0.1:{free_port()}"], [f"tcp/127.0.0.1:{port}"]))
    try:
        for r in requests:
            if isinstance(r, bytes):
                payload = r
            else:
                kind, session, seq, n, text, x = r
                payload = encode(kind, 0, seq, seq % 7, x, 0.01, [x] * n, text, session=session)
            replies = [rep for rep in peer.get(KEY, payload=payload, timeout=5.0) if rep.ok is not None]
            assert len(replies) == 1  # every request answered, none crashed the server
            decode(replies[0].ok.payload.to_bytes())
        # a proper master is still served (after the lease of any session the sequence bound)
        time.sleep(0.6)
        ok, master = [], HandMaster(5)
        for kind, seq in ((SETUP, 10**6), (STEP, 10**6 + 1), (TERMINATE, 10**6 + 2)):
            vals = [0.5, 0.1] if kind == STEP else []
            payload = master.setup(seq, SETUP_REQUEST) if kind == SETUP else master.request(kind, seq, vals)
            rep = next(iter(peer.get(KEY, payload=payload, timeout=5.0)))
            ok.append(master.accepted(rep.ok.payload.to_bytes()).status if kind == SETUP else
                      decode(rep.ok.payload.to_bytes(), key=master.recv).status)
        assert ok == [0, 0, 0]
    finally:
        peer.close()
        server.close()


frame = st.builds(lambda arb, data, ext: can.Message(arbitration_id=arb, data=data, is_extended_id=ext),
                  st.one_of(st.integers(0x100, 0x17F), st.integers(0, 0x7FF)), st.binary(max_size=8), st.booleans())


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(frame, max_size=40))
def test_random_frames_never_kill_the_can_node(fmu_dir, frames):
    comp = LocalFMU("f1.ctrl", fmu_dir / "FollowerController.fmu")
    layout = layout_for(comp.variables, 0x100)
    bus = can.Bus(interface="virtual", channel="fuzz-node")
    node = CanNode(HostedComponent("f1.ctrl", comp), layout, bus, stop_time=1.0)
    try:
        for m in frames:
            if m.is_extended_id and m.arbitration_id > 0x1FFFFFFF:
                continue
            node.handle(m)  # never raises, whatever the frame
        node.host.terminate()
    finally:
        bus.shutdown()


def test_serve_process_answers_setup_terminate_step_with_an_error_and_lives(fmu_dir):
    # SETUP, TERMINATE, then STEP used to step the freed FMU and segfault the server
    from tests.helpers import start_server, stop_server

    port = free_port()
    proc = start_server(["--zenoh", "--listen", f"tcp/127.0.0.1:{port}", "--system", "fuzz", "--fmus", str(fmu_dir),
                         "leader.ctrl=LeaderController"])
    peer = zenoh.open(zenoh_config([f"tcp/127.0.0.1:{free_port()}"], [f"tcp/127.0.0.1:{port}"]))
    try:
        answers, master = [], HandMaster(9)
        for kind, seq, vals in ((SETUP, 1, []), (TERMINATE, 2, []), (STEP, 3, [0.5, 0.1]), (EVAL, 4, [0.5, 0.1]),
                                (DESCRIBE, 5, [])):
            payload = master.setup(seq, SETUP_REQUEST) if kind == SETUP else master.request(kind, seq, vals)
            rep = next(iter(peer.get(KEY, payload=payload, timeout=10.0)))
            m = master.accepted(rep.ok.payload.to_bytes()) if kind == SETUP else decode(rep.ok.payload.to_bytes())
            answers.append((m.status, "not set up" in m.text))
        assert answers == [(0, False), (0, False), (1, True), (1, True), (0, False)]
        assert proc.poll() is None  # alive
    finally:
        peer.close()
        stop_server(proc)
    assert proc.returncode in (0, -15)
