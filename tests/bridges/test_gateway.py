"""A CAN bus reached over Zenoh (formation can-gateway, bridges/gateway.py): the rig's
bus (here a python-can virtual bus with F1's controller-observer as a CAN node on it) joined
to Zenoh by the gateway; the master's CAN component on ``can.Bus(interface="zenoh")``."""

import json
import subprocess
import sys
import time

import can
import numpy as np
import pytest

from bridges.common import BridgeTimeout
from bridges.gateway import CanGateway, decode_frames, encode_frames
from bridges.integrity import Corrupt, seal
from orchestrator.run.runner import run_scenario
from tests.bridges.test_can import channel, covert2, serve_f1_ctrl
from tests.helpers import free_port, interrupt, load_results, settled


def zenoh_spec(port, **kw):
    return {"f1.ctrl": {"transport": "can", "interface": "zenoh", "channel": f"rig1/can0@tcp/127.0.0.1:{port}",
                        "signals": "used", **kw}}


@pytest.fixture
def rig(fmu_dir):
    """(gateway, port, the node's server) on a fresh virtual bus."""
    chan, port = channel(), free_port()
    server, node = serve_f1_ctrl(fmu_dir, "virtual", chan, 150.0)
    gw = CanGateway(can.Bus(interface="virtual", channel=chan), "rig1/can0", listen=[f"tcp/127.0.0.1:{port}"])
    yield gw, port, server
    for close in (gw.close, server.close):
        try:
            close()
        except Exception:
            pass


def test_frames_round_trip_through_the_sample_format():
    msgs = [can.Message(timestamp=1.5, arbitration_id=0x17E, data=b"\x01\x02", is_extended_id=False),
            can.Message(arbitration_id=0x1ABCDEF, data=bytes(range(8)), is_extended_id=True),
            can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=8, is_extended_id=False),
            can.Message(arbitration_id=0x7FF, data=bytes(64), is_fd=True, bitrate_switch=True, is_extended_id=False)]
    sender, seq, back = decode_frames(encode_frames(7, 42, msgs))
    assert (sender, seq) == (7, 42)
    for a, b in zip(msgs, back):
        assert a.equals(b, timestamp_delta=None, check_channel=False)
    for bad in (b"", b"ZCAN\x02" + bytes(20), encode_frames(1, 1, msgs)[:-3]):
        with pytest.raises(Corrupt):
            decode_frames(bad)
        with pytest.raises(ValueError):  # with a right checksum, the parse refuses it
            decode_frames(seal(bad))
    whole = encode_frames(1, 1, msgs)
    for i in range(8 * len(whole)):  # every single-bit flip caught
        bad = bytearray(whole)
        bad[i // 8] ^= 1 << (i % 8)
        with pytest.raises(Corrupt):
            decode_frames(bytes(bad))


def test_covert2_over_the_gateway_equals_the_direct_can_run(fmu_dir, tmp_path, rig):
    gw, port, _ = rig
    stop = 20.0
    oc = run_scenario(covert2(stop, zenoh_spec(port, timeout=2.0)), tmp_path / "gw", fmu_dir, make_figures=False)
    chan = channel()
    server, _ = serve_f1_ctrl(fmu_dir, "virtual", chan, stop)
    try:
        direct = run_scenario(covert2(stop, {"f1.ctrl": {"transport": "can", "interface": "virtual", "channel": chan,
                                                          "signals": "used"}}),
                              tmp_path / "direct", fmu_dir, make_figures=False)
    finally:
        server.close()
    # the same frames cross both: the same numbers, bit for bit
    assert np.array_equal(oc.result.data, direct.result.data)
    st = oc.result.stats["remote"]["f1.ctrl"]
    assert st["received"] == 1 + 2000 + 1 and st["stale"] == st["malformed"] == 0
    g = gw.stats()
    assert g["lost"] == g["reordered"] == g["malformed"] == 0 and g["zenoh_to_bus"] > 2000


def test_killing_the_gateway_ends_the_run_within_two_steps(fmu_dir, tmp_path, rig):
    gw, port, _ = rig

    def kill(k, n):
        if k == 300:
            gw.close()

    with pytest.raises(BridgeTimeout) as info:
        run_scenario(covert2(20.0, zenoh_spec(port, timeout=0.3)), tmp_path / "k", fmu_dir, progress=kill,
                     make_figures=False)
    assert info.value.component == "f1.ctrl" and 3.0 <= info.value.time <= 3.02
    assert "zenoh:rig1/can0" in str(info.value)
    _, s, _ = load_results(tmp_path / "k" / "results.csv")  # what was computed is kept
    assert s["time"][-1] >= 2.95


def test_can_logger_records_the_rig_over_zenoh(fmu_dir, tmp_path, rig):
    """python-can's own logger on the remote bus (``-i zenoh``), then the recording replays."""
    gw, port, _ = rig
    log = tmp_path / "rig.asc"
    p = subprocess.Popen([sys.executable, "-X", "faulthandler", "-m", "can.logger", "-i", "zenoh", "-c",
                          f"rig1/can0@tcp/127.0.0.1:{port}", "-f", str(log)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 20
        while gw.stats()["clients"] < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert gw.stats()["clients"] >= 1, p.stderr.read() if p.poll() is not None else "logger did not join"
        oc = run_scenario(covert2(2.0, zenoh_spec(port, timeout=2.0)), tmp_path / "run", fmu_dir, make_figures=False)
        settled(log)  # the logger has written what reached it (on a loaded machine frames trail the run)
    finally:
        interrupt(p, 120, "python-can's logger on the rig's bus")
    frames = list(can.LogReader(str(log)))
    # the whole bus: the master's frames (inputs 0x100.., CONTROL 0x17E) and the node's answers
    ids = {m.arbitration_id for m in frames}
    assert len(frames) >= 201 * 10 and {0x17E, 0x17F, 0x120} <= ids, (len(frames), sorted(ids)[:10])
    # the recording replays as that run: the node's frames played back, the master's compared
    rx = tmp_path / "replay.log"
    with can.Logger(str(rx)) as w:
        for m in frames:
            m.is_rx = not (0x100 <= m.arbitration_id < 0x120 or m.arbitration_id == 0x17E)
            w.on_message_received(m)
    assert oc.result.error is None
    again = run_scenario(covert2(2.0, {"f1.ctrl": {"transport": "can", "interface": "virtual", "channel": channel(),
                                                    "signals": "used", "replay": str(rx)}}),
                         tmp_path / "replayed", fmu_dir, make_figures=False)
    assert np.array_equal(again.result.data, oc.result.data)
    assert again.result.stats["remote"]["f1.ctrl"]["mismatched_tx"] == 0
    json.dumps(gw.stats())


def test_can_player_puts_a_recording_on_the_rig_over_zenoh(tmp_path):
    """python-can's own player on the remote bus (``-i zenoh``): the rig's bus gets every frame
    of the file, in order, ids, flags and data unchanged."""
    chan, port = channel(), free_port()
    rig_bus = can.Bus(interface="virtual", channel=chan)
    gw = CanGateway(can.Bus(interface="virtual", channel=chan), "rig1/can0", listen=[f"tcp/127.0.0.1:{port}"])
    msgs = [can.Message(timestamp=0.001 * i, arbitration_id=(0x1ABCD00 + i) if i % 3 == 0 else 0x200 + i,
                        is_extended_id=i % 3 == 0, data=bytes([i, 255 - i, i % 7]), channel=0) for i in range(200)]
    log = tmp_path / "in.asc"
    with can.Logger(str(log)) as w:
        for m in msgs:
            w.on_message_received(m)
    try:
        p = subprocess.run([sys.executable, "-m", "can.player", "-i", "zenoh", "-c", f"rig1/can0@tcp/127.0.0.1:{port}",
                            str(log)], capture_output=True, text=True, timeout=60)
        assert p.returncode == 0, p.stderr[-2000:]
        got = []
        while (m := rig_bus.recv(timeout=1.0)) is not None:
            got.append(m)
    finally:
        gw.close()
        rig_bus.shutdown()
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in got] == \
        [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in msgs]
