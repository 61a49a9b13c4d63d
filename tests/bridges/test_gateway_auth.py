"""The CAN bus over Zenoh with a key file (formation can-gateway --key-file): a second Zenoh
peer on the gateway's endpoint, without the key, reads the samples, then injects frames, replays
sniffed ones to the gateway (also to a restarted gateway) and publishes frames as the gateway.
None of its frames reaches the rig's bus or a client; a client stops with one error naming
the bus; a replay is dropped and counted."""

import time

import can
import pytest
import zenoh

from bridges.auth import load_key, write_key
from bridges.common import BridgeError
from bridges.gateway import CanGateway, ZenohCanBus, encode_frames
from bridges.zcan import HEAD
from bridges.zenoh import zenoh_config
from tests.bridges.test_can import channel
from tests.helpers import free_port

KEY = "rig1/can0"


def _wait(cond, what, limit=10.0):
    """Poll ``cond`` until it holds; fail with ``what`` (text, or a function giving it then)."""
    deadline = time.monotonic() + limit
    while not cond():
        assert time.monotonic() < deadline, what() if callable(what) else what
        time.sleep(0.01)


@pytest.fixture
def keyed_rig(tmp_path):
    chan, port = channel(), free_port()
    key_file = write_key(tmp_path / "bus.key")
    rig_side = can.Bus(interface="virtual", channel=chan)  # a node on the rig's bus
    gw = CanGateway(can.Bus(interface="virtual", channel=chan), KEY, listen=[f"tcp/127.0.0.1:{port}"],
                    psk=load_key(key_file, "test"))
    client = can.Bus(interface="zenoh", channel=f"{KEY}@tcp/127.0.0.1:{port}", key_file=str(key_file))
    spy = zenoh.open(zenoh_config([f"tcp/127.0.0.1:{free_port()}"], [f"tcp/127.0.0.1:{port}"]))
    seen, beats = [], []
    sub = spy.declare_subscriber(f"{KEY}/send", lambda s: seen.append(s.payload.to_bytes()))
    alive = spy.declare_subscriber(f"{KEY}/alive", lambda s: beats.append(1))
    _wait(lambda: beats, "the spy never heard the gateway")  # on a link of its own to the gateway
    yield gw, client, rig_side, spy, seen, port, key_file, chan
    sub.undeclare()
    alive.undeclare()
    spy.close()
    for close in (client.shutdown, rig_side.shutdown, gw.close):
        try:
            close()
        except Exception:  # closed by the test already
            pass


def _until_seen(client, seen, arb):
    """The client sends a frame until the spy (its subscriber declared just now) has one."""
    deadline = time.monotonic() + 20.0
    while not seen:
        assert time.monotonic() < deadline, "the spy never saw the client's samples"
        client.send(can.Message(arbitration_id=arb, data=b"\x01", is_extended_id=False))
        time.sleep(0.1)


def _rig_frames(bus, limit=1.0):
    out, deadline = [], time.monotonic() + limit
    while time.monotonic() < deadline:
        m = bus.recv(timeout=0.05)
        if m is not None:
            out.append(m)
    return out


def test_frames_of_anyone_without_the_key_never_reach_the_bus(keyed_rig):
    gw, client, rig_side, spy, seen, port, key_file, chan = keyed_rig
    _until_seen(client, seen, 0x101)
    assert {m.arbitration_id for m in _rig_frames(rig_side)} == {0x101}  # the key holder's frames: on the bus
    # the spy cannot check or make the tag; it takes the header of what it saw
    replay = seen[-1]  # (the spy's own puts reach its subscriber too)
    _, _, sender, seq, to, _ = HEAD.unpack_from(replay)
    bad = can.Message(arbitration_id=0x0AA, data=b"\xff" * 8, is_extended_id=False)

    def attack():  # sent again until the spy's new publisher is routed to the gateway
        spy.put(f"{KEY}/send", encode_frames(sender, seq + 1, [bad], to))  # under the client's id, made-up tag
        spy.put(f"{KEY}/send", replay)  # replayed verbatim
        time.sleep(0.05)
        return gw.forged >= 1 and gw.check.reordered >= 1

    _wait(attack, lambda: f"gateway counters {gw.stats()}")
    assert _rig_frames(rig_side, 0.5) == []  # none of them on the bus
    # the client hears of it in the gateway's heartbeat and stops, in one line naming the bus
    with pytest.raises(can.CanOperationError, match=r"rig1/can0.*\d+ samples failed their authentication tag"):
        _wait(lambda: client.recv(timeout=0.05) is None and False, "the client never stopped", 5.0)


def test_a_forged_bus_sample_stops_the_client_and_a_restarted_gateway_drops_replays(keyed_rig, tmp_path):
    gw, client, rig_side, spy, seen, port, key_file, chan = keyed_rig
    _until_seen(client, seen, 0x102)
    replay = seen[0]
    gw.close()  # the gateway restarts: a new id, the old samples are not for it
    gw2 = CanGateway(can.Bus(interface="virtual", channel=chan), KEY, listen=[f"tcp/127.0.0.1:{port}"],
                     psk=load_key(key_file, "test"))
    try:
        _rig_frames(rig_side, 0.3)
        pub = spy.declare_publisher(f"{KEY}/send")
        _wait(lambda: (pub.put(replay), time.sleep(0.05), gw2.replayed)[2] >= 1,
              lambda: f"the replay never arrived: {gw2.stats()}")
        assert gw2.tx_frames == 0 and [m.arbitration_id for m in _rig_frames(rig_side, 0.3)] == []
        # a frame published as if from the gateway, without the key
        fake = spy.declare_publisher(f"{KEY}/bus")
        forged = encode_frames(gw2.sender, 10**6, [can.Message(arbitration_id=0x7E, is_extended_id=False)])
        with pytest.raises(can.CanOperationError, match="failed their authentication tag"):
            _wait(lambda: fake.put(forged) or client.recv(timeout=0.05) is None and False, "the client never stopped",
                  5.0)
    finally:
        gw2.close()


def test_a_gateway_beyond_loopback_without_a_key_refuses_to_start():
    with pytest.raises(BridgeError, match=r"refusing to join rig1/can0 to Zenoh on tcp/0\.0\.0\.0:\d+ .*--open"):
        CanGateway(can.Bus(interface="virtual", channel=channel()), KEY, listen=[f"tcp/0.0.0.0:{free_port()}"])
    with pytest.raises(can.CanInitializationError, match="key_file: key file .*nokey: not readable"):
        ZenohCanBus(f"{KEY}@tcp/127.0.0.1:{free_port()}", key_file="/nonexistent/nokey", wait=0)


def test_the_gateway_command_refuses_in_one_line(tmp_path):
    import subprocess
    import sys

    def gateway(*args):
        return subprocess.run([sys.executable, "-m", "orchestrator.cli", "can-gateway", "--interface", "virtual",
                               "--channel", channel(), "--key", KEY, *args], capture_output=True, text=True, timeout=60)

    open_one = gateway("--listen", f"tcp/0.0.0.0:{free_port()}")
    bad_key = tmp_path / "k"
    bad_key.write_text("00" * 32)
    bad_key.chmod(0o640)
    loose = gateway("--key-file", str(bad_key))
    for p, why in ((open_one, "without a key file"), (loose, "readable or writable by others")):
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and why in lines[0], p.stderr
