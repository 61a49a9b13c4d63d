"""A second Zenoh peer on the server's endpoint, as an attacker: it reads every request of a run
(its queryable on the component's key gets each one), then injects a changed request with the
sniffed session id, replays sniffed requests, or sets the component up in the sniffed session.
Each run ends bit-identical to the all-local run, or with one error that names the link; never
with changed values. The refused requests are counted on the server."""

import json

import numpy as np
import pytest
import zenoh

from bridges.auth import Exchange, load_key, write_key
from bridges.common import BridgeError, BridgeProtocolError
from bridges.zenoh import SETUP, ZenohServer, decode, encode, zenoh_config
from cosim_core.component import LocalFMU
from orchestrator.model.scenario import load_scenario, resolve
from orchestrator.run.runner import run_scenario
from tests.helpers import free_port

KEY = "formation/paper2_covert1/leader.ctrl/rpc"
STOP, AT = 2.0, 100  # the attack at step 100 (t = 1 s) of 200


def covert1(remote=None):
    return load_scenario(resolve("paper2_covert1")).replace(run={"stop": STOP}, remote=remote or {})


@pytest.fixture(scope="module")
def local_run(fmu_dir, tmp_path_factory):
    return run_scenario(covert1(), tmp_path_factory.mktemp("local"), fmu_dir, make_figures=False).result.data


class Attacker:
    """A peer of its own on the server's endpoint, with no key: a queryable on the component's
    key that answers nothing and keeps every request it receives."""

    def __init__(self, port):
        self.session = zenoh.open(zenoh_config([f"tcp/127.0.0.1:{free_port()}"], [f"tcp/127.0.0.1:{port}"]))
        self.seen = []
        self.q = self.session.declare_queryable(KEY, lambda q: self.seen.append(q.payload.to_bytes()))
        self.answers = []

    def send(self, payload):
        for rep in self.session.get(KEY, payload=payload, timeout=2.0, target=zenoh.QueryTarget.ALL,
                                    consolidation=zenoh.ConsolidationMode.NONE):
            if rep.ok is not None:
                self.answers.append(decode(rep.ok.payload.to_bytes()))

    def last(self, kind=None):
        ms = [(p, decode(p)) for p in self.seen]
        return [(p, m) for p, m in ms if kind is None or m.kind == kind][-1]

    def act(self, attack):
        payload, m = self.last()
        if attack == "inject":  # the next request, inputs changed by +0.001, the tag made up
            self.send(encode(m.kind, 0, m.seq + 1, m.step + 1, m.t + m.dt, m.dt, [v + 0.001 for v in m.values],
                             m.text, session=m.session))
        elif attack == "replay":  # the last request and the first three again, verbatim
            for p in [payload] + self.seen[:3]:
                self.send(p)
        elif attack == "hijack":  # a setup in the sniffed session, with a key exchange of its own
            _, s = self.last(SETUP)
            req = json.loads(s.text)
            req["auth"] = Exchange().offer()
            self.send(encode(SETUP, 0, m.seq + 1, 0, 0.0, 0.0, [], json.dumps(req), session=s.session))

    def close(self):
        self.q.undeclare()
        self.session.close()


@pytest.mark.parametrize("keyed", [False, True], ids=["no key file", "key file"])
@pytest.mark.parametrize("attack", ["read", "replay", "inject", "hijack"])
def test_a_second_peer_never_changes_a_run(fmu_dir, tmp_path, local_run, attack, keyed):
    port = free_port()
    key_file = write_key(tmp_path / "link.key") if keyed else None
    psk = load_key(key_file, "test") if keyed else None
    server = ZenohServer({"leader.ctrl": LocalFMU("leader.ctrl", fmu_dir / "LeaderController.fmu")},
                         system="paper2_covert1", listen=[f"tcp/127.0.0.1:{port}"], psk=psk)
    spy = Attacker(port)
    remote = {"transport": "zenoh", "connect": f"tcp/127.0.0.1:{port}", "pipelined": False, "start_timeout": 30.0}
    if keyed:
        remote["key_file"] = str(key_file)
    try:
        def progress(k, n):
            if k == AT:
                assert len(spy.seen) >= AT, "the attacker's queryable did not receive the run's requests"
                spy.act(attack)

        try:
            oc = run_scenario(covert1({"leader.ctrl": remote}), tmp_path / "r", fmu_dir, progress=progress,
                              make_figures=False)
            outcome = oc.result.data
        except BridgeProtocolError as exc:
            outcome = exc
        c = server.hosts["leader.ctrl"].counters
        stopped = attack == "inject" or (attack == "hijack" and not keyed)
        if stopped:  # one line that names the link and says why
            assert isinstance(outcome, BridgeProtocolError), f"{attack}: the run went on"
            text = str(outcome)
            assert "\n" not in text and f"{KEY} via tcp/127.0.0.1:{port}" in text, text
            assert "authentication" in text or "someone else knows the session id" in text, text
            assert c.forged >= 1
        else:  # every value as in the local run
            assert not isinstance(outcome, Exception), f"{attack}: {outcome}"
            assert np.array_equal(outcome, local_run)
        if attack == "replay":
            assert c.duplicate + c.stale >= 3 and c.forged == 0
        if attack == "hijack" and keyed:  # its setup fails the key file's tag; the session goes on
            assert c.forged == 1 and [a.status for a in spy.answers] == [1]
        if attack == "inject":  # refused: the server never answered the changed request with values
            assert all(a.status != 0 for a in spy.answers) and c.forged == 1
    finally:
        spy.close()
        server.close()


def test_a_master_with_another_key_file_is_refused_in_one_line(fmu_dir, tmp_path):
    port = free_port()
    server = ZenohServer({"leader.ctrl": LocalFMU("leader.ctrl", fmu_dir / "LeaderController.fmu")},
                         system="paper2_covert1", listen=[f"tcp/127.0.0.1:{port}"],
                         psk=load_key(write_key(tmp_path / "server.key"), "test"))
    remote = {"transport": "zenoh", "connect": f"tcp/127.0.0.1:{port}", "start_timeout": 30.0,
              "key_file": str(write_key(tmp_path / "master.key"))}
    try:
        with pytest.raises(BridgeProtocolError, match="describe: a reply .* fails its authentication tag: the "
                                                      "server holds another key file"):
            run_scenario(covert1({"leader.ctrl": remote}), tmp_path / "r", fmu_dir, make_figures=False)
        remote.pop("key_file")  # and one without any
        with pytest.raises(BridgeProtocolError, match="holds a key file"):
            run_scenario(covert1({"leader.ctrl": remote}), tmp_path / "r2", fmu_dir, make_figures=False)
    finally:
        server.close()


def test_key_files(tmp_path):
    p = write_key(tmp_path / "k")
    assert len(load_key(p, "t")) == 32 and (p.stat().st_mode & 0o777) == 0o600
    with pytest.raises(ValueError, match="k: File exists"):
        write_key(p)
    for text, mode, why in (("ab" * 8, 0o600, "expected 32 to 128 hex digits"),
                            ("zz" * 16, 0o600, "expected 32 to 128 hex digits"),
                            ("ab" * 16, 0o644, "readable or writable by others.*chmod 600")):
        q = tmp_path / "bad"
        q.write_text(text)
        q.chmod(mode)
        with pytest.raises(BridgeError, match=f"serve --key-file: key file {q}: {why}"):
            load_key(q, "serve --key-file", BridgeError)


def test_a_server_beyond_loopback_without_a_key_refuses_to_start(fmu_dir):
    fmu = LocalFMU("leader.ctrl", fmu_dir / "LeaderController.fmu")
    with pytest.raises(BridgeError, match=r"refusing to serve on tcp/0\.0\.0\.0:\d+ \(beyond loopback\) without a key"):
        ZenohServer({"leader.ctrl": fmu}, listen=[f"tcp/0.0.0.0:{free_port()}"])


def test_a_key_file_through_the_cli(fmu_dir, tmp_path):
    """`formation keygen`, `formation serve --key-file` and a scenario's key_file (relative to
    the scenario's folder): the run is the local run's values; a master without the file is
    refused in one line, exit 1; a server without one beyond loopback refuses to start, exit 2."""
    import subprocess
    import sys

    from tests.helpers import start_server, stop_server

    def formation(*args):
        return subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], capture_output=True, text=True,
                              timeout=300)

    (tmp_path / "sc").mkdir()
    assert formation("keygen", str(tmp_path / "sc" / "link.key")).returncode == 0
    port = free_port()
    proc = start_server(["--zenoh", "--listen", f"tcp/127.0.0.1:{port}", "--system", "paper2_covert1", "--fmus",
                         str(fmu_dir), "--key-file", str(tmp_path / "sc" / "link.key"), "leader.ctrl=LeaderController"])
    try:
        remote = (f'[remote."leader.ctrl"]\ntransport = "zenoh"\nconnect = "tcp/127.0.0.1:{port}"\n'
                  'system = "paper2_covert1"\n')
        shipped = resolve("paper2_covert1").read_text().replace("stop = 150.0", "stop = 1.0")
        for name, extra in (("keyed", 'key_file = "link.key"\n'), ("open", "")):
            text = shipped.replace('name = "paper2_covert1"', f'name = "{name}"')
            (tmp_path / "sc" / f"{name}.toml").write_text(f"{text}\n{remote}{extra}")
        ok = formation("run", str(tmp_path / "sc" / "keyed.toml"), "--out", str(tmp_path / "o"), "--fmus",
                       str(fmu_dir), "--no-figures", "-q")
        assert ok.returncode == 0, ok.stdout + ok.stderr
        local = formation("run", "paper2_covert1", "--stop", "1", "--out", str(tmp_path / "l"), "--fmus",
                          str(fmu_dir), "--no-figures", "-q")
        assert local.returncode == 0, local.stderr
        assert (tmp_path / "o" / "keyed" / "results.csv").read_bytes() == \
            (tmp_path / "l" / "paper2_covert1" / "results.csv").read_bytes()
        bad = formation("run", str(tmp_path / "sc" / "open.toml"), "--out", str(tmp_path / "o"), "--fmus",
                        str(fmu_dir), "--no-figures", "-q")
        lines = (bad.stdout + bad.stderr).strip().splitlines()
        assert bad.returncode == 1 and len(lines) == 1 and "the server holds a key file" in lines[0], lines
    finally:
        stop_server(proc)
    refused = formation("serve", "--zenoh", "--listen", f"tcp/0.0.0.0:{free_port()}", "--fmus", str(fmu_dir),
                        "leader.ctrl=LeaderController")
    assert refused.returncode == 2 and refused.stderr.strip().splitlines() == [
        refused.stderr.strip()] and "without a key file" in refused.stderr and "--open" in refused.stderr


@pytest.mark.parametrize("way", ["out", "in"])
def test_a_forged_free_running_sample_stops_the_run(fmu_dir, tmp_path, way):
    """Free-running: the cart on the server's clock. A sample with the sniffed session id and a
    made-up tag, as the server's output (``out``) or as the master's input (``in``): the master
    stops with one line (on ``in`` the server closes the session and tells it why)."""
    from bridges.zenoh import SAMPLE

    port = free_port()
    server = ZenohServer({"cart": LocalFMU("cart", fmu_dir / "ReferenceCart.fmu")}, system="paper2_covert1",
                         listen=[f"tcp/127.0.0.1:{port}"], free_running=True, rate=100.0)
    spy = zenoh.open(zenoh_config([f"tcp/127.0.0.1:{free_port()}"], [f"tcp/127.0.0.1:{port}"]))
    seen = []
    sub = spy.declare_subscriber("formation/paper2_covert1/cart/out", lambda s: seen.append(s.payload.to_bytes()))
    pub = spy.declare_publisher(f"formation/paper2_covert1/cart/{way}")
    remote = {"transport": "zenoh", "connect": f"tcp/127.0.0.1:{port}", "mode": "free-running", "timeout": 1.0}

    def progress(k, n):
        if k == 100:
            assert seen, "the spy never saw a sample"
            m = decode(seen[-1])
            pub.put(encode(SAMPLE, 0, m.seq + 10**6, m.step, m.t, m.dt, [9.0] * len(m.values), session=m.session))

    try:
        sc = covert1({"cart": remote}).replace(run={"realtime": 1.0})
        with pytest.raises(BridgeProtocolError) as info:
            run_scenario(sc, tmp_path / "fr", fmu_dir, progress=progress, make_figures=False)
        text = str(info.value)
        assert "\n" not in text and "formation/paper2_covert1/cart/out" in text
        assert ("fails its authentication tag" if way == "out" else "the server stopped the session") in text
        assert server.hosts["cart"].counters.forged == (1 if way == "in" else 0)
    finally:
        sub.undeclare()
        pub.undeclare()
        spy.close()
        server.close()
