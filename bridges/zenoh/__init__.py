"""Zenoh bridge: any component of a system served from another process or machine.

Key expressions (``<prefix>`` = ``formation/<system>/<instance>``, e.g.
``formation/paper2_covert1/leader.ctrl``):

| key | who | what |
|---|---|---|
| ``<prefix>/rpc`` | queryable of the server | lockstep requests: describe, setup, eval, step, terminate |
| ``<prefix>/in`` | master publishes | free-running: the inputs, once per communication step |
| ``<prefix>/out`` | server publishes | free-running: the outputs, at the server's own rate |
| ``<prefix>/var/<variable>`` | server publishes | free-running: each output alone (float64 LE), for other tools |

Messages are binary, little-endian: header ``<2sBBBIQQddH`` = magic ``b"FC"``, version 4, kind,
status, sequence number, session id, step number, t, dt, n; then n float64 values; then
optional UTF-8 text (JSON for describe/setup, the error for an error status); then the
16-byte authentication tag of all of it under the session's key (:mod:`bridges.auth`); then a
CRC-32C of all of that (:mod:`bridges.integrity`). A lockstep request without a valid answer within
``retry`` is sent again with the same sequence number (the server answers it from its cache).

A lockstep session is bound to one master: the master draws a random 64-bit session id at
SETUP; the server then serves only requests carrying it (others get an ERROR reply and are
counted as ``foreign``) until that master sends TERMINATE or stays silent for the lease
(``--lease``, default 10 s). The master, for its part, binds to the Zenoh id of the server that
answered SETUP: replies from any other participant are ignored and counted, and two servers
answering SETUP on one key stop the run with one error. The session id names the session; what
keeps others out is its key, agreed in SETUP (:mod:`bridges.auth`): a request with the right id
and a wrong tag is refused (``forged``) and closes the session, whose master then stops.

Sessions are Zenoh peers with explicit endpoints (loopback by default), multicast scouting
off: nothing listens on all interfaces unless an endpoint says so; no router is needed.
"""

from __future__ import annotations

from dataclasses import dataclass

from bridges import options
from cosim_core import checks
from cosim_core.transports import Transport

from ..auth import load_key
from ..common import START_TIMEOUT, BridgeError, SampleLog
from .protocol import (
    DESCRIBE,
    ERROR,
    EVAL,
    EXTRA,
    HDR,
    MAGIC,
    MALFORMED,
    OK,
    SAMPLE,
    SETUP,
    STALE,
    STEP,
    TERMINATE,
    VERSION,
    Malformed,
    Message,
    acquire_session,
    decode,
    encode,
    release_session,
    zenoh_config,
)
from .remote import ZenohRemote
from .server import ZenohServer

# --- the transport ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ZenohOptions:
    """``[remote."<component>"]`` with ``transport = "zenoh"``."""

    connect: tuple = checks.opt((), options.endpoint_list)  # endpoints of the server
    listen: tuple = checks.opt((), options.endpoint_list)  # default tcp/127.0.0.1:0
    key: str | None = checks.opt(None, checks.text_value)  # default formation/<system>/<instance>
    system: str | None = checks.opt(None, checks.name_value)  # default: the system's name
    mode: str = checks.opt("lockstep", checks.one_of("lockstep", "free-running"))
    timeout: float = checks.opt(1.0, checks.positive(3600.0))  # [s] no valid answer: the run stops
    retry: float = checks.opt(0.2, checks.positive(3600.0))  # [s] no valid answer: the same request sent again
    start_timeout: float = checks.opt(START_TIMEOUT, checks.positive(86400.0))  # [s] a server still starting
    max_age: float | None = checks.opt(None, checks.positive(3600.0))  # [s] free-running: older samples count
    log: str | None = checks.opt(None, checks.written_path)  # CSV of every exchanged sample
    config: str | None = checks.opt(None, checks.read_path)  # Zenoh configuration file (TLS, ACL)
    # a key file shared with the server (formation serve --key-file; formation keygen writes one):
    # only its holders set the component up, and the master knows the server holds it (bridges.auth)
    key_file: str | None = checks.opt(None, checks.read_path)
    # lockstep: the session's credentials (up to 16 hex digits; default: drawn at random per run):
    # a master restarted with the same one takes its component over at once, without waiting for
    # the server's lease of the dead master's session
    session: str | None = checks.opt(None, checks.text_value)
    # lockstep: the server answers with the outputs at t and steps after answering, while the
    # master goes on (false: it steps first and answers with the outputs after the step too)
    pipelined: bool = checks.opt(True, checks.flag)


def _remote(name, spec, system_name, options, index):
    return ZenohRemote(name, spec, system_name, options=options)


def add_arguments(group) -> None:
    group.add_argument("--listen", action="append", help="Zenoh endpoint to listen on (default tcp/127.0.0.1:7447)")
    group.add_argument("--connect", action="append", help="Zenoh endpoint to connect to")
    group.add_argument("--system", default="formation", help="system name in the key expressions")
    group.add_argument("--zenoh-config", help="Zenoh configuration file (JSON5): TLS, mutual TLS, access control")
    group.add_argument("--lease", type=float, default=10.0,
                       help="seconds a silent master keeps its session before another may set the component up")
    group.add_argument("--publish-variables", action="store_true", help="also publish every output on its own key")
    group.add_argument("--log", help="CSV log of every exchanged sample")
    group.add_argument("--key-file", help="key file shared with the masters (formation keygen writes one): only its "
                                          "holders set a component up")
    group.add_argument("--open", action="store_true",
                       help="serve beyond loopback without a key file: anyone who reaches the endpoint may set a "
                            "component up")


def serve(hosts: dict, args, plans: dict) -> ZenohServer:
    """``formation serve --zenoh``: the instances behind queryables of one Zenoh peer."""
    for ep_list, opt in ((args.listen, "--listen"), (args.connect, "--connect")):
        if ep_list:
            options.endpoints(ep_list, f"serve {opt}", BridgeError)
    checks.safe_name(args.system, "serve --system", BridgeError)
    checks.number(args.lease, "serve --lease", 0.0, 86400.0, lo_open=True, err=BridgeError)
    default_listen = [] if args.zenoh_config else ["tcp/127.0.0.1:7447"]
    psk = load_key(args.key_file, "serve --key-file", BridgeError) if args.key_file else None
    server = ZenohServer(hosts, system=args.system, listen=args.listen or default_listen, connect=args.connect,
                         config_file=args.zenoh_config, lease=args.lease, free_running=args.free_running,
                         rate=args.rate, publish_variables=args.publish_variables,
                         log=SampleLog(args.log) if args.log else None, psk=psk, open_link=args.open)
    where = ", ".join(args.listen or default_listen) or f"the endpoints of {args.zenoh_config}"
    for n in hosts:
        print(f"serving {n} on {server.prefix(n)}/rpc at {where}"
              f"{' (free-running at %g Hz)' % args.rate if args.free_running else ''}", flush=True)
    return server


TRANSPORT = Transport("zenoh", ZenohOptions, _remote, serve, add_arguments,
                      "a component served by another process or machine over Zenoh (formation serve --zenoh)")

__all__ = [
    "DESCRIBE",
    "ERROR",
    "EVAL",
    "EXTRA",
    "HDR",
    "MAGIC",
    "MALFORMED",
    "Malformed",
    "Message",
    "OK",
    "SAMPLE",
    "SETUP",
    "STALE",
    "STEP",
    "TERMINATE",
    "TRANSPORT",
    "VERSION",
    "ZenohOptions",
    "ZenohRemote",
    "ZenohServer",
    "acquire_session",
    "add_arguments",
    "decode",
    "encode",
    "release_session",
    "serve",
    "zenoh_config",
]
