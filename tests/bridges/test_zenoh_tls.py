"""Zenoh with mutual TLS (certificates made here with openssl): a served controller gives the
plain run's results bit for bit; a peer without a certificate gets nothing."""

import json
import logging
import shutil
import subprocess
import time

import numpy as np
import pytest
import zenoh

from bridges.common import BridgeTimeout
from bridges.zenoh import ZenohRemote, ZenohServer, zenoh_config
from cosim_core.component import LocalFMU
from cosim_core.system import ComponentSpec
from orchestrator.model.scenario import load_scenario, resolve
from orchestrator.run.runner import run_scenario
from tests.helpers import free_port


def _openssl(*args, cwd):
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    if shutil.which("openssl") is None:
        pytest.fail("openssl is needed to make the test certificates (Debian: openssl)")
    d = tmp_path_factory.mktemp("certs")
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes"]
    _openssl("req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem", "-days", "2", "-subj", "/CN=test CA", cwd=d)
    (d / "ext.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n")
    for n in ("server", "master", "intruder"):  # the common name is what access control names
        _openssl("req", *ec, "-keyout", f"{n}.key", "-out", f"{n}.csr", "-subj", f"/CN={n}", cwd=d)
        _openssl("x509", "-req", "-in", f"{n}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
                 "-out", f"{n}.pem", "-days", "2", "-extfile", "ext.cnf", cwd=d)
    return d


def config_file(d, name, listen, connect=(), cert=True, acl=None):
    tls = {"root_ca_certificate": str(d / "ca.pem"), "enable_mtls": True}
    if cert:
        for side in ("listen", "connect"):
            tls[f"{side}_certificate"], tls[f"{side}_private_key"] = str(d / f"{name}.pem"), str(d / f"{name}.key")
    path = d / f"{name}-{'cert' if cert else 'nocert'}{'-acl' if acl else ''}.json5"
    conf = {"mode": "peer", "listen": {"endpoints": list(listen)}, "connect": {"endpoints": list(connect)},
            "transport": {"link": {"tls": tls}}}
    if acl:
        conf["access_control"] = acl
    path.write_text(json.dumps(conf))
    return path


def test_mutual_tls_run_equals_plain_and_a_peer_without_certificate_gets_nothing(certs, fmu_dir, tmp_path):
    port = free_port()
    server = ZenohServer({"leader.ctrl": LocalFMU("leader.ctrl", fmu_dir / "LeaderController.fmu")},
                         system="paper2_covert1",
                         config_file=config_file(certs, "server", [f"tls/127.0.0.1:{port}"]))
    try:
        sc = load_scenario(resolve("paper2_covert1"))
        sc = sc.replace(run={"stop": 5.0})
        master_conf = str(config_file(certs, "master", [f"tcp/127.0.0.1:{free_port()}"]))
        sc = sc.replace(remote={"leader.ctrl": {"transport": "zenoh", "connect": [f"tls/127.0.0.1:{port}"],
                                                "timeout": 5.0, "config": master_conf}})
        tls_run = run_scenario(sc, tmp_path / "tls", fmu_dir, make_figures=False)
        sc = sc.replace(remote={})
        plain = run_scenario(sc, tmp_path / "plain", fmu_dir, make_figures=False)
        assert np.array_equal(tls_run.result.data, plain.result.data)
        assert tls_run.result.stats["remote"]["leader.ctrl"]["received"] >= 500  # one exchange per step
        # without a certificate: the TLS handshake fails, no query reaches the server
        nocert = config_file(certs, "master", [f"tcp/127.0.0.1:{free_port()}"], [f"tls/127.0.0.1:{port}"], cert=False)
        peer = zenoh.open(zenoh.Config.from_file(str(nocert)))
        try:
            replies = list(peer.get("formation/paper2_covert1/leader.ctrl/rpc", timeout=2.0))
            assert [r for r in replies if r.ok is not None] == []
        finally:
            peer.close()
        spec = ComponentSpec("leader.ctrl", str(fmu_dir / "LeaderController.fmu"), {},
                             {"transport": "zenoh", "connect": [f"tls/127.0.0.1:{port}"], "timeout": 1.0,
                              "start_timeout": 2.0})
        with pytest.raises(BridgeTimeout, match="never answered describe"):
            ZenohRemote("leader.ctrl", spec, "paper2_covert1")
        assert server.hosts["leader.ctrl"].counters.foreign == 0
    finally:
        server.close()


def test_access_control_serves_only_the_named_master(certs, fmu_dir, tmp_path):
    # both certificates are signed by the CA (TLS lets both in); Zenoh's access control in the
    # server's configuration file lets only the common name "master" query the component
    acl = {"enabled": True, "default_permission": "deny",
           "rules": [{"id": "rpc", "messages": ["query", "reply", "declare_queryable"],
                      "flows": ["ingress", "egress"], "permission": "allow", "key_exprs": ["formation/**"]}],
           "subjects": [{"id": "master", "cert_common_names": ["master"]}],
           "policies": [{"rules": ["rpc"], "subjects": ["master"]}]}
    port = free_port()
    server = ZenohServer({"leader.ctrl": LocalFMU("leader.ctrl", fmu_dir / "LeaderController.fmu")},
                         system="paper2_covert1",
                         config_file=config_file(certs, "server", [f"tls/127.0.0.1:{port}"], acl=acl))
    try:
        sc = load_scenario(resolve("paper2_covert1"))
        sc = sc.replace(run={"stop": 2.0})

        def remote(who, **kw):
            return {"leader.ctrl": {"transport": "zenoh", "connect": [f"tls/127.0.0.1:{port}"], "timeout": 2.0,
                                    "config": str(config_file(certs, who, [f"tcp/127.0.0.1:{free_port()}"])), **kw}}
        sc = sc.replace(remote=remote("master"))
        allowed = run_scenario(sc, tmp_path / "master", fmu_dir, make_figures=False)
        sc = sc.replace(remote={})
        plain = run_scenario(sc, tmp_path / "plain", fmu_dir, make_figures=False)
        assert np.array_equal(allowed.result.data, plain.result.data)
        sc = sc.replace(remote=remote("intruder", start_timeout=2.0))  # never let in: never answered
        with pytest.raises(BridgeTimeout, match="never answered describe"):
            run_scenario(sc, tmp_path / "intruder", fmu_dir, make_figures=False)
        # every request the server got is the master's (its stats are taken before its terminate)
        master_sent = allowed.result.stats["remote"]["leader.ctrl"]["sent"] + 1
        assert server.hosts["leader.ctrl"].counters.received == master_sent
        # another local peer, its certificate signed by the same CA, sends SETUP itself: no reply,
        # the server never sees it, the component stays free for the master
        from bridges.zenoh import SETUP, encode

        peer = zenoh.open(zenoh.Config.from_file(str(config_file(certs, "intruder", [f"tcp/127.0.0.1:{free_port()}"],
                                                                 [f"tls/127.0.0.1:{port}"]))))
        try:
            time.sleep(1.0)
            setup = json.dumps({"start": 0.0, "stop": 1.0, "parameters": {}, "inputs": [], "outputs": []})
            replies = list(peer.get("formation/paper2_covert1/leader.ctrl/rpc", timeout=2.0,
                                    payload=encode(SETUP, 0, 1, 0, 0.0, 0.0, [], setup, session=99)))
            assert [r for r in replies if r.ok is not None] == []
        finally:
            peer.close()
        host = server.hosts["leader.ctrl"]
        assert host.counters.received == master_sent and host.state == "idle"
    finally:
        server.close()


def test_listening_beyond_loopback_without_tls_is_warned(caplog):
    with caplog.at_level(logging.WARNING, logger="bridges.zenoh"):
        zenoh_config(["tcp/127.0.0.1:0"])
        assert not caplog.records
        zenoh_config(["tcp/0.0.0.0:0"])
    assert "without TLS" in caplog.text and "tcp/0.0.0.0:0" in caplog.text


def test_can_gateway_over_mutual_tls_equals_the_direct_bus_and_refuses_a_peer_without_certificate(certs, fmu_dir,
                                                                                                  tmp_path):
    import can

    from bridges.gateway import CanGateway
    from tests.bridges.test_can import channel, covert2, serve_f1_ctrl

    port, chans = free_port(), (channel(), channel())
    server, _ = serve_f1_ctrl(fmu_dir, "virtual", chans[0], 2.0)
    gw = CanGateway(can.Bus(interface="virtual", channel=chans[0]), "rig1/can0", [],
                    config_file=config_file(certs, "server", [f"tls/127.0.0.1:{port}"]))
    try:
        master = config_file(certs, "master", [f"tcp/127.0.0.1:{free_port()}"], [f"tls/127.0.0.1:{port}"])
        spec = {"transport": "can", "interface": "zenoh", "channel": "rig1/can0", "signals": "used", "timeout": 2.0,
                "bus": {"config": str(master)}}  # the certificates: Zenoh's configuration file
        over_tls = run_scenario(covert2(2.0, {"f1.ctrl": spec}), tmp_path / "tls", fmu_dir, make_figures=False)
        nocert = config_file(certs, "intruder", [f"tcp/127.0.0.1:{free_port()}"], [f"tls/127.0.0.1:{port}"],
                             cert=False)
        with pytest.raises(can.CanInitializationError, match="no gateway heard"):
            can.Bus(interface="zenoh", channel="rig1/can0", config=str(nocert), wait=2.0)
        assert gw.stats()["bus_to_zenoh"] > 0 and gw.stats()["refused"] == 0
    finally:
        gw.close()
        server.close()
    server, _ = serve_f1_ctrl(fmu_dir, "virtual", chans[1], 2.0)
    try:
        direct = run_scenario(covert2(2.0, {"f1.ctrl": {"transport": "can", "interface": "virtual", "channel": chans[1],
                                                        "signals": "used"}}), tmp_path / "direct", fmu_dir,
                              make_figures=False)
    finally:
        server.close()
    assert over_tls.result.error is None and np.array_equal(over_tls.result.data, direct.result.data)
