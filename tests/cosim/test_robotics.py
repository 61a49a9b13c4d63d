"""Runs in robotics tools, read back by what this project did not write: ``--format mcap``
through the ``mcap`` library's reader, every message checked against its channel's JSON schema
by ``jsonschema`` and against the same run's ``results.csv``; ``--live`` through a WebSocket
client of this test's own (the Foxglove WebSocket protocol: advertise, subscribe, binary
message frames) against the run's results."""

import json
import math
import struct
import subprocess
import sys

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from orchestrator.cli import main
from tests.helpers import load_results, wait_line

pytestmark = pytest.mark.cosim

LIVE_SCENARIO = """name = "live_fdi"
title = "F1 actuator FDI from 2 s"
[run]
stop = 4.0
[detector]
threshold = 0.05
arm_time = 1.5
[[attack]]
robot = "f1"
type = "fdi"
onset = 2.0
offset = [4.0, 1.0]
"""


def _fields(schema):
    """column name -> field of a component channel's schema (the column is in its description)."""
    return {p["description"].split(" [")[0]: k for k, p in schema["properties"].items()}


def test_mcap_holds_every_recorded_value_of_results_csv_and_the_alarms(fmu_dir, tmp_path):
    args = ["paper2_covert1", "--stop", "91", "--no-figures", "-q", "--fmus", str(fmu_dir)]
    assert main(["run", *args, "--out", str(tmp_path / "csv")]) == 0
    assert main(["run", *args, "--out", str(tmp_path / "mcap"), "--format", "mcap"]) == 0
    folder = tmp_path / "mcap" / "paper2_covert1"
    assert not (folder / "results.csv").exists()
    cols, series, data = load_results(tmp_path / "csv" / "paper2_covert1" / "results.csv")
    units = json.loads((folder / "metadata.json").read_text())["units"]
    summary = json.loads((folder / "summary.json").read_text())
    with open(folder / "results.mcap", "rb") as f:
        reader = make_reader(f)
        info = reader.get_summary()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        msgs: dict = {}
        for _schema, channel, message in reader.iter_messages(log_time_order=True):
            msgs.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
    schemas = {c.topic: json.loads(info.schemas[c.schema_id].data) for c in info.channels.values()}
    assert all(info.schemas[c.schema_id].encoding == "jsonschema" and c.message_encoding == "json"
               for c in info.channels.values())
    assert meta["formation-cosim"]["scenario"] == "paper2_covert1" and meta["formation-cosim"]["status"] == "ok"
    assert json.loads(meta["summary"]["json"])["robots"] == summary["robots"]
    # every recorded column is a field of its component's channel, at every row, equal to the CSV's value
    seen = set()
    for topic in (t for t in schemas if t not in ("/formation/poses", "/alarms")):
        fields = _fields(schemas[topic])
        rows = msgs[topic]
        assert len(rows) == len(data), topic
        assert [t for t, _ in rows] == [round(x * 1e9) for x in series["time"]], topic
        for col, key in fields.items():
            got = np.array([m[key] for _, m in rows], dtype=float)
            assert np.array_equal(got, series[col]), col
            assert schemas[topic]["properties"][key]["description"] == col + (f" [{units[col]}]" if units[col] else "")
            seen.add(col)
        for _, m in rows[:: max(1, len(rows) // 20)]:  # a sample of messages against their schema
            jsonschema.validate(m, schemas[topic])
    assert seen == set(cols[1:])
    # the poses: one per robot and the cart, in the plane, the heading as a unit quaternion about z
    poses = msgs["/formation/poses"]
    assert len(poses) == len(data) and len(poses[-1][1]["poses"]) == 4
    jsonschema.validate(poses[-1][1], schemas["/formation/poses"])
    q = poses[-1][1]["poses"][1]["orientation"]  # after the cart: the leader
    assert math.isclose(2 * math.atan2(q["z"], q["w"]), series["leader.plant.pose.theta"][-1], abs_tol=1e-12)
    # the alarms: the leader's aux detector at the instant the summary gives, nothing else
    alarms = msgs["/alarms"]
    at = summary["robots"]["leader"]["aux_alarm_time"]
    assert [(m["name"], m["level"]) for _, m in alarms] == [("leader.aux", 3)] and math.isclose(at, 90.02)
    assert alarms[0][0] == round(at * 1e9) and "90.02 s" in alarms[0][1]["message"]
    jsonschema.validate(alarms[0][1], schemas["/alarms"])


def _client(url, limit=60.0, quiet=1.0):
    """A Foxglove WebSocket client: subscribes, in one request, to every channel advertised
    until ``quiet`` seconds pass without a new one (as a client subscribes to its layout's
    topics once it knows them), then collects the message frames until the server closes.
    Returns ({topic: [(time, msg)]}, [server time])."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    topics, got, times, pending, sub = {}, {}, [], [], {}
    with connect(url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"], open_timeout=limit) as ws:
        idle = 0.0
        while idle < limit:
            try:
                frame = ws.recv(timeout=quiet)
            except TimeoutError:  # quiet: subscribe to what was advertised; nothing for `limit`: give up
                idle += quiet
                if pending:
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": len(sub) + i + 1, "channelId": c["id"]} for i, c in enumerate(pending)]}))
                    sub.update({len(sub) + i + 1: c["topic"] for i, c in enumerate(pending)})
                    pending = []
                continue
            except ConnectionClosed:  # closed by the server at the end of the run
                break
            idle = 0.0
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "advertise":
                    new = [c for c in op["channels"] if c["id"] not in topics]
                    topics.update({c["id"]: c["topic"] for c in new})
                    pending += new
                continue
            if frame[0] == 1:  # message data: subscription id, log time, payload
                sid, ns = struct.unpack_from("<IQ", frame, 1)
                got.setdefault(sub[sid], []).append((ns, json.loads(frame[13:])))
            elif frame[0] == 2:  # time
                times.append(struct.unpack_from("<Q", frame, 1)[0])
    return got, times


def test_live_serves_every_row_and_the_alarm_to_a_websocket_client(fmu_dir, tmp_path):
    sc = tmp_path / "live.toml"
    sc.write_text(LIVE_SCENARIO)
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", str(sc), "--out", str(tmp_path / "o"),
                             "--no-figures", "--fmus", str(fmu_dir), "--live", "127.0.0.1:0", "--live-wait", "60",
                             "--realtime", "4"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out = wait_line(proc, lambda ln: ln.startswith("live: ws://"), 120, "the live server's address")
        url = out.lines[0].split()[1]
        got, times = _client(url)
        text = out.all(120)
    finally:
        proc.kill()
    assert proc.returncode == 0 and "live_fdi: ok" in text, text
    cols, series, data = load_results(tmp_path / "o" / "live_fdi" / "results.csv")
    summary = json.loads((tmp_path / "o" / "live_fdi" / "summary.json").read_text())
    plant = got["/f1/plant"]
    assert len(plant) == len(data) == 81  # every recorded row, 0-4 s at 0.05 s
    assert [t for t, _ in plant] == [round(x * 1e9) for x in series["time"]]
    assert np.array_equal([m["pose_x"] for _, m in plant], series["f1.plant.pose.x"])
    assert np.array_equal([m["residual_norm"] for _, m in got["/f1/ctrl"]], series["f1.ctrl.residual.norm"])
    assert len(got["/formation/poses"]) == len(data)
    alarms = got["/alarms"]
    assert [m["name"] for _, m in alarms] == ["f1.ctrl"], alarms
    assert alarms[0][0] == round(summary["robots"]["f1"]["alarm_time"] * 1e9) == round(2.07e9)
    assert times == sorted(times) and times[-1] == round(4e9)


def test_a_diverged_run_keeps_its_mcap_and_its_summary(fmu_dir, tmp_path):
    """A 10-robot chain diverges within 0.2 s: the run ends with its error (exit 1) and what it
    computed is kept in results.mcap, every last message valid against its schema, the status
    in its metadata."""
    sc = tmp_path / "chain.toml"
    sc.write_text('name = "chain"\n[formation]\nrobots = 10\ntopology = "chain"\nmax_amplification = 1000\n'
                  '[run]\nstop = 1.0\n')
    assert main(["run", str(sc), "--out", str(tmp_path / "o"), "--format", "mcap", "--no-figures", "-q",
                 "--fmus", str(fmu_dir)]) == 1
    folder = tmp_path / "o" / "chain"
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["status"] == "error" and "diverged" in summary["error"]
    with open(folder / "results.mcap", "rb") as f:
        reader = make_reader(f)
        info = reader.get_summary()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        last = {}
        for schema, channel, message in reader.iter_messages():
            last[channel.topic] = (json.loads(schema.data), json.loads(message.data))
    assert meta["formation-cosim"]["status"] == "error" and json.loads(meta["summary"]["json"])["status"] == "error"
    for schema, msg in last.values():
        jsonschema.validate(msg, schema)
    assert info.statistics.message_count > 0


def test_non_finite_values_are_null_in_messages_their_schemas_allow():
    """A row with NaN and inf (what a diverging run records last): Real fields null, the pose at
    the origin, every message valid against its schema; the alarm edge and its own time."""
    from orchestrator.run.topics import AlarmEdges, Layout

    cols = ["time", "r.plant.pose.x", "r.plant.pose.y", "r.plant.pose.theta", "r.ctrl.alarm", "r.ctrl.alarm_time",
            "r.ctrl.x_hat[2]"]
    types = ["Real", "Real", "Real", "Real", "Boolean", "Real", "Real"]
    lay = Layout(cols, ["s", "m", "m", "rad", "", "s", "m"], types, ["r.plant", "r.ctrl"])
    schemas = lay.all_schemas()
    msgs = dict(lay.messages([1.0, float("nan"), 2.0, float("inf"), 0, -1.0, 3.0]))
    assert msgs["/r/plant"] == {"pose_x": None, "pose_y": 2.0, "pose_theta": None}
    assert msgs["/formation/poses"]["poses"][0]["position"] == {"x": 0.0, "y": 0.0, "z": 0.0}
    assert msgs["/r/ctrl"]["x_hat_2"] == 3.0 and msgs["/r/ctrl"]["alarm"] is False
    for topic, m in msgs.items():
        jsonschema.validate(m, schemas[topic])
    edges = AlarmEdges(lay)
    assert edges.feed([1.0, 0, 0, 0, 0, -1.0, 0]) == []
    ((at, ev),) = edges.feed([1.05, 0, 0, 0, 1, 1.02, 0])
    assert at == 1.02 and ev["name"] == "r.ctrl" and ev["level"] == 3
    jsonschema.validate(ev, schemas["/alarms"])
    assert edges.feed([1.1, 0, 0, 0, 1, 1.02, 0]) == []  # raised once


def test_live_exits_after_the_run_with_clients_that_never_finish_the_handshake(fmu_dir, tmp_path):
    # two TCP clients held open through the run: one sends nothing, one half a WebSocket upgrade
    # (before: the process waited for them as long as they kept their sockets open)
    import socket
    import time

    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", "attack_free", "--stop", "1",
                             "--realtime", "2", "--no-figures", "--fmus", str(fmu_dir), "--out", str(tmp_path / "o"),
                             "--live", "127.0.0.1:0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    clients = []
    try:
        port = int(proc.stdout.readline().split()[1].rsplit(":", 1)[1])
        clients = [socket.create_connection(("127.0.0.1", port), timeout=5) for _ in range(2)]
        clients[1].sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upg")
        line = proc.stdout.readline()
        ran = time.monotonic()
        assert line.startswith("attack_free: ok"), line
        proc.wait(timeout=15)
        after = time.monotonic() - ran
        err = proc.stderr.read()
        assert [c.recv(16) for c in clients] == [b"", b""]  # each was closed by the server
    finally:
        proc.kill()
        for c in clients:
            c.close()
    assert proc.returncode == 0 and after < 2.5, (proc.returncode, after, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "cut off 2 connection(s) that had not finished the WebSocket handshake" in lines[0], err
