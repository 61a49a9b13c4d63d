"""Zenoh bridge over real Zenoh sessions on loopback: served components give the all-local
results bit for bit; a killed participant ends the run; bad traffic is rejected and counted."""

import json
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from bridges.auth import Exchange
from bridges.common import BridgeTimeout
from bridges.integrity import seal
from bridges.zenoh import MAGIC, SETUP, STEP, ZenohServer, decode, encode, zenoh_config
from bridges.zenoh.protocol import CORRUPT, Corrupted, Malformed
from cosim_core.component import LocalFMU
from orchestrator.model.scenario import load_scenario, resolve
from orchestrator.run.runner import run_scenario
from tests.helpers import free_port, load_results, start_server, stop_server


def covert1(remote, stop=None):
    sc = load_scenario(resolve("paper2_covert1"))
    return sc.replace(run={"stop": stop} if stop is not None else None, remote=remote)


def remote_spec(port, **kw):
    return {"transport": "zenoh", "connect": f"tcp/127.0.0.1:{port}", **kw}


@pytest.fixture()
def server(fmu_dir):
    port = free_port()
    proc = start_server(["--zenoh", "--listen", f"tcp/127.0.0.1:{port}", "--system", "paper2_covert1",
                         "--fmus", str(fmu_dir), "leader.ctrl=LeaderController", "f1.aux=AuxDetector"])
    yield port, proc
    stop_server(proc)


def test_codec_round_trip_and_rejections():
    msg = encode(STEP, 0, 7, 12, 0.12, 0.01, [1.5, -2.0], "x", session=2**64 - 1)
    assert decode(msg) == (STEP, 0, 7, 12, 0.12, 0.01, [1.5, -2.0], "x", 2**64 - 1)
    body = msg[:-4]
    for bad in (b"", MAGIC + b"\x01", b"XX" + body[2:], body[:2] + b"\x09" + body[3:], body[:-9]):
        with pytest.raises(Malformed):  # with its checksum right, the parse refuses it
            decode(seal(bad))
        with pytest.raises(Corrupted):  # as it came, its checksum does not match
            decode(bad)
    # every flip of 1 or 2 bits is caught (CRC-32C: Hamming distance >= 6 at this length)
    bits = 8 * len(msg)
    for i in range(bits):
        one = bytearray(msg)
        one[i // 8] ^= 1 << (i % 8)
        with pytest.raises(Corrupted):
            decode(bytes(one))
        for j in range(i + 1, bits, 7):
            two = bytearray(one)
            two[j // 8] ^= 1 << (j % 8)
            with pytest.raises(Corrupted):
                decode(bytes(two))


def test_covert1_with_served_controller_and_aux_is_bit_for_bit(server, fmu_dir, run_all, tmp_path):
    port, _ = server
    sc = covert1({"leader.ctrl": remote_spec(port), "f1.aux": remote_spec(port)})
    oc = run_scenario(sc, tmp_path / "remote", fmu_dir, make_figures=False)
    cols_r, _, remote = load_results(tmp_path / "remote" / "results.csv")
    cols_l, _, local = load_results(run_all / "paper2_covert1" / "results.csv")
    assert cols_r == cols_l
    assert np.array_equal(remote, local)
    st = oc.result.stats["remote"]
    # one exchange per step each: the controller evaluates and steps in one (EVAL_STEP), the aux
    # detector steps (its outputs depend on its state only); plus describe, setup, the last
    # evaluation and extras at a few recording instants
    assert 15000 <= st["leader.ctrl"]["received"] <= 15010 and 15000 <= st["f1.aux"]["received"] <= 15010
    assert all(v["malformed"] == 0 and v["stale"] == 0 for v in st.values())
    s_r = json.loads((tmp_path / "remote" / "summary.json").read_text())["robots"]
    s_l = json.loads((run_all / "paper2_covert1" / "summary.json").read_text())["robots"]
    assert s_r == s_l


def test_killed_participant_ends_the_run_within_two_steps(server, fmu_dir, tmp_path):
    port, proc = server
    sc = covert1({"leader.ctrl": remote_spec(port, timeout=0.5)}, stop=30.0)

    def kill_at_10s(k, n):
        if k == 1000:
            proc.kill()
            proc.wait()

    with pytest.raises(BridgeTimeout) as info:
        run_scenario(sc, tmp_path / "killed", fmu_dir, progress=kill_at_10s, make_figures=False)
    err = info.value
    assert err.component == "leader.ctrl" and 10.0 <= err.time <= 10.02
    assert "leader.ctrl" in str(err) and "no valid answer" in str(err)
    _, s, _ = load_results(tmp_path / "killed" / "results.csv")
    assert s["time"][-1] >= 9.95
    meta = json.loads((tmp_path / "killed" / "metadata.json").read_text())
    assert meta["status"] == "error" and "leader.ctrl" in meta["error"]


def test_restarted_participant_reattaches(fmu_dir, tmp_path):
    port = free_port()
    args = ["--zenoh", "--listen", f"tcp/127.0.0.1:{port}", "--system", "paper2_covert1", "--fmus", str(fmu_dir),
            "leader.ctrl=LeaderController"]
    results = []
    for i in range(2):
        proc = start_server(args)
        try:
            oc = run_scenario(covert1({"leader.ctrl": remote_spec(port)}, stop=2.0), tmp_path / f"r{i}", fmu_dir,
                              make_figures=False)
            results.append(oc.result.data)
        finally:
            stop_server(proc)
    assert np.array_equal(results[0], results[1])


def test_bad_traffic_rejected_counted_and_the_run_goes_on(fmu_dir, tmp_path):
    port = free_port()
    served = LocalFMU("leader.ctrl", fmu_dir / "LeaderController.fmu")
    server = ZenohServer({"leader.ctrl": served}, system="paper2_covert1", listen=[f"tcp/127.0.0.1:{port}"])
    rogue = zenoh.open(zenoh_config([f"tcp/127.0.0.1:{free_port()}"], [f"tcp/127.0.0.1:{port}"]))
    key = "formation/paper2_covert1/leader.ctrl/rpc"
    # a rogue queryable on the master's key answers garbage to every request
    garbage = rogue.declare_queryable(key, lambda q: q.reply(q.key_expr, b"\x00garbage"))
    answers, impostor = [], []

    def echo_made_up(q):  # answers every request as the server would, with made-up outputs
        m = decode(q.payload.to_bytes())
        q.reply(q.key_expr, encode(m.kind, 0, m.seq, m.step, m.t, m.dt, [0.123] * 12, session=m.session))

    setup = json.dumps({"start": 0.0, "stop": 6.0, "parameters": {}, "inputs": ["y.x"], "outputs": ["torque.tau_v"],
                        "auth": Exchange().offer()})

    def attack(k, n):
        if k == 300:
            impostor.append(rogue.declare_queryable(key, echo_made_up))
            for sel, payload in ((key + "/x", encode(STEP, 0, 1, 0, 0.0, 0.01, [])),  # wrong key
                                 (key, b"FC\x01"),  # fails its checksum
                                 (key, seal(b"FC\x01")),  # checksum right, shorter than a header
                                 (key, encode(SETUP, 0, 9, 0, 0.0, 0.0, [], setup, session=77)),  # takeover
                                 (key, encode(STEP, 0, 5, 0, 0.0, 0.01, [0.0] * 12))):  # another session
                for rep in rogue.get(sel, payload=payload, timeout=1.0, target=zenoh.QueryTarget.ALL,
                                     consolidation=zenoh.ConsolidationMode.NONE):
                    if rep.ok is not None:
                        try:
                            answers.append(decode(rep.ok.payload.to_bytes())[1])
                        except ValueError:
                            pass

    try:
        # not pipelined: the master reads every answer to each request (pipelined, it stops at
        # the server's and does not see the foreign ones that come later)
        oc = run_scenario(covert1({"leader.ctrl": remote_spec(port, pipelined=False)}, stop=6.0), tmp_path / "r",
                          fmu_dir, progress=attack, make_figures=False)
        local = run_scenario(covert1({}, stop=6.0), tmp_path / "l", fmu_dir, make_figures=False)
        assert np.array_equal(oc.result.data, local.result.data)
        c = server.hosts["leader.ctrl"].counters
        assert (c.unexpected_key, c.malformed, c.corrupt, c.foreign) == (1, 1, 1, 2)
        # the server: ERROR (takeover), ERROR (foreign step), MALFORMED x2, CORRUPT; the impostor: 2 OK
        assert sorted(answers) == [0, 0, 1, 1, 2, 2, CORRUPT]
        client = oc.result.stats["remote"]["leader.ctrl"]
        # garbage replies: malformed until the master bound the server (describe and setup, once
        # the rogue's queryable is known to the master's session), then refused as foreign like
        # every impostor reply (one request per step, evaluation and step in one: 600 garbage
        # replies and 300 impostor replies after step 300)
        assert client["malformed"] + client["corrupt"] <= 2 and client["foreign"] >= 900
    finally:
        for q in impostor:
            q.undeclare()
        garbage.undeclare()
        rogue.close()
        server.close()


def test_free_running_component_with_realtime_pacing(fmu_dir, tmp_path):
    # the cart runs on its own clock at 100 Hz; the master, paced to the wall clock, reads its
    # latest sample and the leader still tracks it
    port = free_port()
    cart = LocalFMU("cart", fmu_dir / "ReferenceCart.fmu")
    server = ZenohServer({"cart": cart}, system="paper2_covert1", listen=[f"tcp/127.0.0.1:{port}"],
                         free_running=True, rate=100.0, publish_variables=True)
    seen = []
    watcher = zenoh.open(zenoh_config([f"tcp/127.0.0.1:{free_port()}"], [f"tcp/127.0.0.1:{port}"]))
    sub = watcher.declare_subscriber("formation/paper2_covert1/cart/var/pose.x",
                                     lambda s: seen.append(np.frombuffer(s.payload.to_bytes(), "<f8")[0]))
    try:
        sc = covert1({"cart": remote_spec(port, mode="free-running", timeout=0.5, max_age=0.05,
                                          log=str(tmp_path / "samples.csv"))}, stop=3.0)
        sc = sc.replace(run={"realtime": 1.0})
        t0 = time.monotonic()
        oc = run_scenario(sc, tmp_path / "fr", fmu_dir, make_figures=False)
        assert time.monotonic() - t0 >= 3.0  # paced: not faster than the wall clock
        st = oc.result.stats
        assert st["realtime"]["factor"] == 1.0 and st["realtime"]["jitter_p50_s"] < 0.005
        fr = st["remote"]["cart"]
        assert fr["received"] >= 200 and fr["max_age_s"] < 0.5
        _, s, _ = load_results(tmp_path / "fr" / "results.csv")
        # the cart as the master saw it: 0.8 m/s, lagging the wall clock by at most a few samples
        assert abs(s["cart.pose.x"][-1] - 0.8 * 3.0) < 0.3
        assert s["cart.pose.x"][-1] > s["cart.pose.x"][len(s["time"]) // 2] > 0
        assert len(seen) > 100 and seen[-1] > 0
        lines = (tmp_path / "samples.csv").read_text().splitlines()
        assert lines[0].startswith("wall_time,direction") and len(lines) > 300
    finally:
        sub.undeclare()
        watcher.close()
        server.close()


def test_impostor_present_before_setup_stops_the_run(fmu_dir, tmp_path):
    # a participant that answers like the server from the start: the master cannot tell which
    # one is the server, and says so instead of running with either
    port = free_port()
    server = ZenohServer({"leader.ctrl": LocalFMU("leader.ctrl", fmu_dir / "LeaderController.fmu")},
                         system="paper2_covert1", listen=[f"tcp/127.0.0.1:{port}"])
    rogue = zenoh.open(zenoh_config([f"tcp/127.0.0.1:{free_port()}"], [f"tcp/127.0.0.1:{port}"]))

    def echo(q):
        m = decode(q.payload.to_bytes())
        q.reply(q.key_expr, encode(m.kind, 0, m.seq, m.step, m.t, m.dt, [0.5] * 12, '{"variables": []}',
                                   session=m.session))

    key = "formation/paper2_covert1/leader.ctrl/rpc"
    impostor = rogue.declare_queryable(key, echo)
    # ready: a peer that joins as the master does hears both (observed, not slept on)
    probe = zenoh.open(zenoh_config([f"tcp/127.0.0.1:{free_port()}"], [f"tcp/127.0.0.1:{port}"]))
    hello = encode(SETUP, 0, 0, 0, 0.0, 0.0, [], "not json", session=1)
    deadline = time.monotonic() + 30
    while len({str(r.replier_id) for r in probe.get(key, payload=hello, timeout=2.0, target=zenoh.QueryTarget.ALL,
                                                     consolidation=zenoh.ConsolidationMode.NONE)}) < 2:
        assert time.monotonic() < deadline, "the impostor's queryable was not reachable within 30 s"
        time.sleep(0.05)
    probe.close()
    try:
        from bridges.common import BridgeProtocolError

        # two answers to describe, or the impostor's setup answer without the key exchange
        with pytest.raises(BridgeProtocolError, match="2 participants answer|setup: a reply .* fails its authenticat"):
            run_scenario(covert1({"leader.ctrl": remote_spec(port)}, stop=1.0), tmp_path / "r", fmu_dir,
                         make_figures=False)
    finally:
        impostor.undeclare()
        rogue.close()
        server.close()


def test_a_step_failing_after_its_answer_is_the_error_of_the_next_request(fmu_dir):
    """Pipelined exchange: the host answers with the outputs at t, then steps; a step that
    fails there (a plant fed a non-finite torque) is reported by the next request, never lost."""
    from bridges.common import BridgeStateError, HostedComponent

    host = HostedComponent("p", LocalFMU("p", fmu_dir / "RobotPlant.fmu"))
    host.setup(0.0, 1.0, {}, ["torque.tau_v", "torque.tau_w"], ["pose.x"], session=5)
    now, _ = host.eval_then(1, 0, 0.0, 0.01, [1.0, 0.0], session=5)
    host.finish_step()
    assert now == [0.0] and host.deferred_error is None
    host.eval_then(2, 1, 0.01, 0.01, [float("nan"), 0.0], session=5)
    host.finish_step()  # the step fails here, after the answer
    with pytest.raises(BridgeStateError, match=r"the step from t=0.01 failed: .*torque input is not finite"):
        host.evaluate(3, 2, 0.02, [0.0, 0.0], session=5)
    assert not host.lock.locked()
    host.terminate()


VICTIM = """
import sys
from tests.bridges.test_zenoh import covert1, remote_spec
from orchestrator.run.runner import run_scenario
port, fmus, out = int(sys.argv[1]), sys.argv[2], sys.argv[3]

def said(k, n):
    if k == 100:
        print("stepping", flush=True)

run_scenario(covert1({"leader.ctrl": remote_spec(port, session="c0ffee", timeout=5.0)}, stop=60.0), out, fmus,
             progress=said, make_figures=False)
"""


def test_a_killed_master_is_taken_over_at_once_by_one_with_its_credentials(fmu_dir, tmp_path):
    import signal
    import subprocess
    import sys

    from bridges.common import BridgeProtocolError

    port = free_port()
    proc = start_server(["--zenoh", "--listen", f"tcp/127.0.0.1:{port}", "--system", "paper2_covert1", "--fmus",
                         str(fmu_dir), "--lease", "60", "leader.ctrl=LeaderController"])
    try:
        victim = subprocess.Popen([sys.executable, "-c", VICTIM, str(port), str(fmu_dir), str(tmp_path / "v")],
                                  stdout=subprocess.PIPE, text=True,
                                  cwd=Path(__file__).resolve().parents[2])
        assert victim.stdout.readline().strip() == "stepping"
        victim.send_signal(signal.SIGKILL)  # no terminate sent: the server holds the session for its lease
        victim.wait()
        with pytest.raises(BridgeProtocolError, match=r"bound to another master's session.*lease 60 s"):
            run_scenario(covert1({"leader.ctrl": remote_spec(port, timeout=5.0)}, stop=1.0), tmp_path / "other",
                         fmu_dir, make_figures=False)
        t0 = time.monotonic()
        again = run_scenario(covert1({"leader.ctrl": remote_spec(port, session="c0ffee", timeout=5.0)}, stop=2.0),
                             tmp_path / "again", fmu_dir, make_figures=False)
        assert time.monotonic() - t0 < 30.0  # not the 60 s lease
        local = run_scenario(covert1({}, stop=2.0), tmp_path / "local", fmu_dir, make_figures=False)
        assert np.array_equal(again.result.data, local.result.data)
    finally:
        stop_server(proc)
