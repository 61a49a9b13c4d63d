"""Zenoh bridge: any component of a system served from another process or machine.

Key expressions (``<prefix>`` = ``formation/<system>/<instance>``, e.g.
``formation/paper2_covert1/leader.ctrl``):

| key | who | what |
|---|---|---|
| ``<prefix>/rpc`` | queryable of the server | lockstep requests: describe, setup, eval, step, terminate |
| ``<prefix>/in`` | master publishes | free-running: the inputs, once per communication step |
| ``<prefix>/out`` | server publishes | free-running: the outputs, at the server's own rate |
| ``<prefix>/var/<variable>`` | server publishes | free-running: each output alone (float64 LE), for other tools |

Messages are binary, little-endian: header ``<2sBBBIQQddH`` = magic ``b"FC"``, version 2, kind,
status, sequence number, session id, step number, t, dt, n; then n float64 values; then
optional UTF-8 text (JSON for describe/setup, the error for an error status).

A lockstep session is bound to one master: the master draws a random 64-bit session id at
SETUP; the server then serves only requests carrying it (others get an ERROR reply and are
counted as ``foreign``) until that master sends TERMINATE or stays silent for the lease
(``--lease``, default 10 s). The master, for its part, binds to the Zenoh id of the server that
answered SETUP: replies from any other participant are ignored and counted, and two servers
answering SETUP on one key stop the run with one error.

Sessions are Zenoh peers with explicit endpoints (loopback by default), multicast scouting
off: nothing listens on all interfaces unless an endpoint says so; no router is needed.
"""

from __future__ import annotations

import json
import logging
import secrets
import struct
import threading
import time
from dataclasses import dataclass
from typing import NamedTuple

import zenoh

from orchestrator.core import checks
from orchestrator.core.checks import is_loopback
from orchestrator.core.component import Component
from orchestrator.core.transports import Transport, parse_options

from .common import (
    BridgeError,
    BridgeProtocolError,
    BridgeStateError,
    BridgeTimeout,
    Counters,
    HostedComponent,
    RemoteInputs,
    SampleLog,
    variables_from_description,
)

logger = logging.getLogger(__name__)

HDR = struct.Struct("<2sBBBIQQddH")
MAGIC, VERSION = b"FC", 2
DESCRIBE, SETUP, EVAL, STEP, TERMINATE, SAMPLE, EXTRA = 1, 2, 3, 4, 5, 6, 7
OK, ERROR, MALFORMED, STALE = 0, 1, 2, 3
KINDS = {DESCRIBE, SETUP, EVAL, STEP, TERMINATE, SAMPLE, EXTRA}
DEFAULT_LISTEN = "tcp/127.0.0.1:0"


class Malformed(ValueError):
    pass


class Message(NamedTuple):
    kind: int
    status: int
    seq: int
    step: int
    t: float
    dt: float
    values: list
    text: str
    session: int


def encode(kind, status, seq, step, t, dt, values=(), text: str = "", session: int = 0) -> bytes:
    n = len(values)
    return (HDR.pack(MAGIC, VERSION, kind, status, seq & 0xFFFFFFFF, session & 0xFFFFFFFFFFFFFFFF,
                     step & 0xFFFFFFFFFFFFFFFF, t, dt, n)
            + struct.pack(f"<{n}d", *values) + text.encode())


def decode(buf: bytes) -> Message:
    """The message in ``buf``; raises :class:`Malformed`."""
    if len(buf) < HDR.size:
        raise Malformed(f"{len(buf)} bytes, shorter than the {HDR.size}-byte header")
    magic, version, kind, status, seq, session, step, t, dt, n = HDR.unpack_from(buf)
    if magic != MAGIC or version != VERSION:
        raise Malformed(f"magic/version {magic!r}/{version}, expected {MAGIC!r}/{VERSION}")
    if kind not in KINDS:
        raise Malformed(f"unknown kind {kind}")
    end = HDR.size + 8 * n
    if len(buf) < end:
        raise Malformed(f"{len(buf)} bytes for {n} values (need {end})")
    values = list(struct.unpack_from(f"<{n}d", buf, HDR.size))
    text = buf[end:].decode("utf-8", "replace")
    return Message(kind, status, seq, step, t, dt, values, text, session)


def zenoh_config(listen=None, connect=None, config_file=None) -> zenoh.Config:
    """A peer on explicit endpoints with multicast scouting off.

    ``config_file``: a Zenoh configuration file (JSON5) for what this project does not set
    itself, TLS (``transport/link/tls``: certificates, ``enable_mtls``) and access control
    (``access_control``) above all; ``listen``/``connect`` given here replace the file's."""
    if config_file is not None:
        try:
            c = zenoh.Config.from_file(str(config_file))
        except Exception as exc:
            raise BridgeError(f"{config_file}: not a usable Zenoh configuration ({exc})") from None
    else:
        c = zenoh.Config()
        c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    if listen or config_file is None:
        c.insert_json5("listen/endpoints", json.dumps(list(listen) if listen else [DEFAULT_LISTEN]))
    if connect or config_file is None:
        c.insert_json5("connect/endpoints", json.dumps(list(connect or [])))
    exposed = [ep for ep in _config_list(c, "listen/endpoints") if not ep.startswith("tls/") and not is_loopback(ep)]
    if exposed:
        logger.warning("Zenoh listens on %s without TLS: anyone who reaches it can join the session (give a Zenoh "
                       "configuration with TLS, see README 'Securing a Zenoh link')", ", ".join(exposed))
    return c


def _config_list(c: zenoh.Config, key: str) -> list:
    try:
        v = json.loads(c.get_json(key))
    except Exception:
        return []
    if isinstance(v, dict):  # per-mode endpoints {"peer": [...], ...}
        v = [e for eps in v.values() for e in (eps or [])]
    return [str(e) for e in v or []]


def _as_list(v):
    if v is None or v == "":
        return []
    if isinstance(v, str):
        return [s.strip() for s in v.split(",") if s.strip()]
    return list(v)


_SESSIONS: dict = {}  # (listen, connect) -> [session, users]
_SESSIONS_LOCK = threading.Lock()


def acquire_session(listen, connect, config_file=None) -> zenoh.Session:
    """A session per (listen, connect, config), shared by the remote components of a run and
    closed with the last of them: a participant restarted between runs is reached afresh."""
    key = (tuple(listen), tuple(connect), config_file)
    with _SESSIONS_LOCK:
        entry = _SESSIONS.get(key)
        if entry is None:
            try:
                session = zenoh.open(zenoh_config(listen, connect, config_file))
            except BridgeError:
                raise
            except Exception as exc:
                raise BridgeError(f"Zenoh session on {', '.join(listen) or 'the configured endpoints'} could not be "
                                  f"opened ({exc})") from None
            entry = _SESSIONS[key] = [session, 0]
        entry[1] += 1
        return entry[0]


def release_session(session) -> None:
    with _SESSIONS_LOCK:
        for key, entry in list(_SESSIONS.items()):
            if entry[0] is session:
                entry[1] -= 1
                if entry[1] <= 0:
                    del _SESSIONS[key]
                    session.close()
                return


# --- serving side --------------------------------------------------------------------------


class ZenohServer:
    """Serves components over Zenoh: lockstep (queryable) or free-running (own clock)."""

    def __init__(self, hosts: dict, system: str = "formation", listen=None, connect=None,
                 free_running: bool = False, rate: float = 100.0, publish_variables: bool = False,
                 log: SampleLog | None = None, session: zenoh.Session | None = None, config_file=None,
                 lease: float = 10.0):
        self.hosts = {n: (h if isinstance(h, HostedComponent) else HostedComponent(n, h, log, lease))
                      for n, h in hosts.items()}
        self.system, self.free_running, self.rate = system, free_running, rate
        self.publish_variables = publish_variables
        self._own = session is None
        if session is None:
            try:
                session = zenoh.open(zenoh_config(_as_list(listen) or ([] if config_file else [DEFAULT_LISTEN]),
                                                  _as_list(connect), config_file))
            except BridgeError:
                raise
            except Exception as exc:
                raise BridgeError(f"Zenoh session could not be opened on {listen or 'the configured endpoints'} "
                                  f"({exc})") from None
        self.session = session
        self._decl = []
        self._threads = []
        self._stop = threading.Event()
        self._latest_in: dict = {}
        for name, host in self.hosts.items():
            prefix = f"formation/{system}/{name}"
            self._decl.append(self.session.declare_queryable(f"{prefix}/**", self._on_query(name, host, prefix)))
            if free_running:
                self._decl.append(self.session.declare_subscriber(f"{prefix}/in", self._on_input(name, host)))

    def prefix(self, name) -> str:
        return f"formation/{self.system}/{name}"

    def _reply(self, query, *args, **kw):
        query.reply(query.key_expr, encode(*args, **kw))

    def _on_query(self, name, host: HostedComponent, prefix):
        rpc = f"{prefix}/rpc"

        def handler(query):
            try:
                if str(query.key_expr) != rpc:
                    host.counters.add("unexpected_key")
                    self._reply(query, DESCRIBE, MALFORMED, 0, 0, 0.0, 0.0, text=f"unexpected key {query.key_expr}")
                    return
                buf = query.payload.to_bytes() if query.payload is not None else b""
                try:
                    m = decode(buf)
                except Malformed as exc:
                    host.counters.add("malformed")
                    self._reply(query, DESCRIBE, MALFORMED, 0, 0, 0.0, 0.0, text=str(exc))
                    return
                host.counters.add("received")
                self._dispatch(query, name, host, m)
            except BaseException as exc:  # never let a request kill the server
                logger.error("%s: request failed: %s: %s", name, type(exc).__name__, exc)
                try:
                    self._reply(query, DESCRIBE, ERROR, 0, 0, 0.0, 0.0, text=f"{type(exc).__name__}: {exc}")
                except BaseException:
                    logger.debug("reply failed", exc_info=True)

        return handler

    def _dispatch(self, query, name, host, m: Message):
        kind, seq, step, t, dt, session = m.kind, m.seq, m.step, m.t, m.dt, m.session

        def reply(status, values=(), text="", k=kind):
            self._reply(query, k, status, seq, step, t, dt, values, text=text, session=session)

        if kind == DESCRIBE:
            reply(OK, text=json.dumps({"variables": host.describe(), "free_running": self.free_running,
                                       "rate": self.rate}))
            return
        if kind == SETUP:
            try:
                req = json.loads(m.text)
                args = [req[k] for k in ("start", "stop", "parameters", "inputs", "outputs")]
                if not (isinstance(args[2], dict) and isinstance(args[3], list) and isinstance(args[4], list)):
                    raise ValueError("parameters must be an object, inputs and outputs lists")
            except (ValueError, KeyError, TypeError) as exc:
                host.counters.add("malformed")
                reply(MALFORMED, text=f"setup request unreadable ({type(exc).__name__}: {exc})")
                return
            if session == 0:
                host.counters.add("malformed")
                reply(MALFORMED, text="setup without a session id")
                return
            try:
                out = host.setup(*args, session=session)
            except Exception as exc:
                reply(ERROR, text=str(exc))
                return
            reply(OK, out)
            if self.free_running:
                self._start_clock(name, host, args[0])
            return
        if kind == EXTRA:
            try:
                names = json.loads(m.text)
                out = host.extra(names if isinstance(names, list) else [], session)
            except Exception as exc:
                reply(ERROR, text=str(exc))
                return
            reply(OK, out)
            return
        if kind == TERMINATE:
            try:
                host.terminate(session)
            except BridgeStateError as exc:
                reply(ERROR, text=str(exc))
                return
            reply(OK)
            return
        if kind in (EVAL, STEP):
            if host.state != "ready" or session != host.session:
                try:
                    host._require(session, "step" if kind == STEP else "evaluate")  # counts and explains
                except BridgeStateError as exc:
                    reply(ERROR, text=str(exc))
                return
            cached = host.check_seq(seq)
            if cached is False:
                reply(STALE, text=f"sequence {seq} <= {host.last_seq}")
                return
            if cached is not None:
                query.reply(query.key_expr, cached)
                return
            if len(m.values) != len(host.inputs):
                host.counters.add("malformed")
                reply(MALFORMED, text=f"{len(m.values)} inputs, expected {len(host.inputs)}")
                return
            try:
                out = (host.evaluate(seq, step, t, m.values, session) if kind == EVAL
                       else host.step(seq, step, t, dt, m.values, session))
            except Exception as exc:
                reply(ERROR, text=str(exc))
                return
            rep = encode(kind, OK, seq, step, t, dt, out, session=session)
            host.last_seq, host.last_reply = seq, rep
            host.counters.add("sent")
            query.reply(query.key_expr, rep)
            return
        host.counters.add("malformed")
        reply(MALFORMED, text=f"kind {kind} not served")

    # free-running: the component runs on the server's wall clock
    def _on_input(self, name, host):
        def handler(sample):
            try:
                kind, _, seq, step, t, dt, values, _, session = decode(sample.payload.to_bytes())
            except Malformed:
                host.counters.add("malformed")
                return
            if session != host.session:
                host.counters.add("foreign")
                return
            last = self._latest_in.get(name)
            if kind != SAMPLE or len(values) != len(host.inputs):
                host.counters.add("malformed")
            elif last is not None and seq <= last[0]:
                host.counters.add("duplicate" if seq == last[0] else "stale")
            else:
                host.counters.add("received")
                self._latest_in[name] = (seq, values)
        return handler

    def _start_clock(self, name, host, t0):
        pub = self.session.declare_publisher(f"{self.prefix(name)}/out")
        var_pubs = ([self.session.declare_publisher(f"{self.prefix(name)}/var/{v}") for v in host.outputs]
                    if self.publish_variables else [])

        def loop():
            dt, k, t = 1.0 / self.rate, 0, t0
            wall0 = time.perf_counter()
            while not self._stop.is_set() and host.ready:
                latest = self._latest_in.get(name)
                inputs = latest[1] if latest else None
                try:
                    if inputs is not None:
                        out = host.step(k, k, t, dt, inputs, host.session)
                    else:
                        out = host.evaluate(k, k, t, [0.0] * len(host.inputs), host.session) if host.inputs else \
                            host.step(k, k, t, dt, [], host.session)
                except Exception:
                    logger.exception("%s: free-running step failed", name)
                    break
                pub.put(encode(SAMPLE, OK, k, k, t, dt, out, session=host.session))
                for p, v in zip(var_pubs, out):
                    p.put(struct.pack("<d", v))
                host.counters.add("sent")
                k += 1
                t = t0 + k * dt
                delay = wall0 + k * dt - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)

        th = threading.Thread(target=loop, name=f"free-running {name}", daemon=True)
        th.start()
        self._threads.append(th)

    def close(self):
        self._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)
        for d in self._decl:
            try:
                d.undeclare()
            except Exception:
                logger.debug("undeclare failed", exc_info=True)
        for h in self.hosts.values():
            h.terminate()
        if self._own:
            self.session.close()


# --- master side ---------------------------------------------------------------------------


class ZenohRemote(RemoteInputs, Component):
    """A component served over Zenoh, behind the same protocol as a local FMU
    (options: :class:`ZenohOptions`, from ``spec.remote`` unless given)."""

    def __init__(self, name: str, spec, system_name: str = "formation", session: zenoh.Session | None = None,
                 options: ZenohOptions | None = None):
        o = options or parse_options(spec.remote or {}, f"component '{name}'", BridgeError)[1]
        self.name, self.mode, self.timeout, self.max_age = name, o.mode, o.timeout, o.max_age
        self.key = o.key or f"formation/{o.system or system_name}/{name}"
        self.connect = list(o.connect)
        self._own_session = session is None
        self.config_file = o.config
        self.session = session or acquire_session(list(o.listen) or ([] if o.config else [DEFAULT_LISTEN]),
                                                  self.connect, o.config)
        self.log = SampleLog(o.log) if o.log else None
        self.counters = Counters()
        self.seq = 0
        self.t = 0.0
        self.k = 0
        self.session_id = 0  # drawn at setup
        self.server_id = None  # Zenoh id of the server bound at setup
        # every queryable on the key answers (a rogue one cannot hide the server); we pick the
        # valid reply
        self._querier = self.session.declare_querier(f"{self.key}/rpc", timeout=self.timeout,
                                                     target=zenoh.QueryTarget.ALL,
                                                     consolidation=zenoh.ConsolidationMode.NONE)
        # first contact: the link to the server may still be coming up; retry until the timeout
        deadline = time.monotonic() + max(self.timeout, 2.0)
        while True:
            try:
                info = self._call(DESCRIBE, 0, 0.0, 0.0, [], "", what="describe", timeout_hint=True)
                break
            except BridgeTimeout:
                if time.monotonic() > deadline:
                    self._close()
                    raise
                time.sleep(0.05)
        self.variables = variables_from_description(json.loads(info[1])["variables"])
        self._pub = None
        self._sub = None
        self._latest = None
        self._latest_lock = threading.Lock()

    def where(self) -> str:
        return f"{self.key}/rpc via {', '.join(self.connect) or 'scouting'}"

    def _call(self, kind, step, t, dt, values, text="", what="", timeout_hint=False):
        self.seq += 1
        seq = self.seq
        msg = encode(kind, OK, seq, step, t, dt, values, text, session=self.session_id)
        self.counters.add("sent")
        if self.log is not None:
            self.log.write("tx", self.name, what or str(kind), seq, step, t, values)
        got, repliers, refused = None, set(), None
        for reply in self._querier.get(payload=msg):
            if reply.ok is None:
                continue
            replier = str(reply.replier_id) if reply.replier_id is not None else "?"
            if self.server_id is not None and replier != self.server_id:
                self.counters.add("foreign")  # another participant answering on our key
                continue
            try:
                m = decode(reply.ok.payload.to_bytes())
            except Malformed:
                self.counters.add("malformed")
                continue
            if m.seq != seq or m.kind != kind or m.session != self.session_id:
                self.counters.add("stale" if m.seq < seq else "foreign")
                continue
            if m.status == MALFORMED:
                self.counters.add("malformed")
                refused = refused or f"{what}: the server rejected the request: {m.text}"
                continue
            if m.status != OK:
                refused = refused or f"{what} failed on the server: {m.text}"
                continue
            repliers.add(replier)
            got = (m.values, m.text, replier)
        if got is None and refused is not None:
            raise BridgeProtocolError(self.name, t, refused)
        if got is None:
            hint = " (is `formation serve` running there?)" if timeout_hint else ""
            raise BridgeTimeout(self.name, t,
                                f"no answer to {what} from {self.where()} within {self.timeout:g} s{hint}")
        if len(repliers) > 1:
            raise BridgeProtocolError(self.name, t, f"{what}: {len(repliers)} participants answer on {self.key}/rpc "
                                                    f"(Zenoh ids {', '.join(sorted(repliers))}); refusing to guess "
                                                    "which one is the server")
        self.counters.add("received")
        if self.log is not None:
            self.log.write("rx", self.name, what or str(kind), seq, step, t, got[0])
        return got

    def setup(self, start_time, stop_time, parameters, inputs, outputs):
        self.t, self.k = start_time, 0
        self.inputs, self.outputs = list(inputs), list(outputs)
        self.in_values = [0.0] * len(inputs)
        req = {"start": start_time, "stop": stop_time, "parameters": parameters, "inputs": inputs, "outputs": outputs}
        self.session_id = secrets.randbits(64) | 1
        self.server_id = None
        self.out_values, _, self.server_id = self._call(SETUP, 0, start_time, 0.0, [], json.dumps(req), what="setup")
        if len(self.out_values) != len(outputs):
            raise BridgeProtocolError(self.name, start_time, f"setup: {len(self.out_values)} outputs answered, "
                                                             f"expected {len(outputs)}")
        self.feedthrough = self.has_feedthrough(self.variables, list(inputs), list(outputs))
        self._dirty = False
        if self.mode == "free-running":
            self._pub = self.session.declare_publisher(f"{self.key}/in")
            self._sub = self.session.declare_subscriber(f"{self.key}/out", self._on_sample)
            self._in_seq = 0
            self._last_rx = time.perf_counter()
            self.max_age = self.max_age if self.max_age is not None else 0.05

    def _on_sample(self, sample):
        try:
            kind, status, seq, step, t, dt, values, _, session = decode(sample.payload.to_bytes())
        except Malformed:
            self.counters.add("malformed")
            return
        if session != self.session_id:
            self.counters.add("foreign")
            return
        with self._latest_lock:
            if kind != SAMPLE or len(values) != len(self.outputs):
                self.counters.add("malformed")
            elif self._latest is not None and seq <= self._latest[0]:
                self.counters.add("duplicate" if seq == self._latest[0] else "stale")
            else:
                self.counters.add("received")
                self._latest = (seq, time.perf_counter(), t, values)
                if self.log is not None:
                    self.log.write("rx", self.name, "sample", seq, step, t, values)

    def get_outputs(self):
        if self.mode == "lockstep" and self._dirty and self.feedthrough:
            self.out_values = self._call(EVAL, self.k, self.t, 0.0, self.in_values, what="eval")[0]
            self._dirty = False
        return self.out_values

    def step(self, t, h):
        self.t = t
        if self.mode == "lockstep":
            self.out_values = self._call(STEP, self.k, t, h, self.in_values, what="step")[0]
            self._dirty = False
        else:
            self._in_seq += 1
            self._pub.put(encode(SAMPLE, OK, self._in_seq, self.k, t, h, self.in_values, session=self.session_id))
            if self.log is not None:
                self.log.write("tx", self.name, "sample", self._in_seq, self.k, t, self.in_values)
            now = time.perf_counter()
            with self._latest_lock:
                latest = self._latest
            if latest is None or now - latest[1] > self.timeout:
                since = now - (latest[1] if latest else self._last_rx)
                raise BridgeTimeout(self.name, t, f"no sample on {self.key}/out for {since:.3g} s "
                                                  f"(timeout {self.timeout:g} s)")
            age = now - latest[1]
            if age > self.max_age:
                self.counters.add("stale_samples")
            with self.counters.lock:
                self.counters.max_age_s = max(self.counters.max_age_s, age)
            self.out_values = latest[3]
        self.k += 1

    def get_extra(self, names):
        """Non-Real outputs (alarms, flags), read at recording instants only."""
        if self.mode == "free-running":
            return [float("nan")] * len(names)
        return self._call(EXTRA, self.k, self.t, 0.0, [], json.dumps(list(names)), what="get_extra")[0]

    def terminate(self):
        if self.session is None:
            return
        try:
            self._call(TERMINATE, self.k, self.t, 0.0, [], what="terminate")
        except Exception:  # the server may be gone: nothing to save
            logger.debug("%s: terminate not answered", self.name)
        self._close()

    def _close(self):
        for d in (getattr(self, "_sub", None), getattr(self, "_pub", None), self._querier):
            if d is not None:
                try:
                    d.undeclare()
                except Exception:
                    logger.debug("undeclare failed", exc_info=True)
        self._sub = self._pub = self._querier = None
        if self.log is not None:
            self.log.close()
            self.log = None
        if self._own_session and self.session is not None:
            release_session(self.session)
        self.session = None

    def stats(self) -> dict:
        return {"transport": "zenoh", "mode": self.mode, "key": self.key, **self.counters.as_dict()}


# --- the transport ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ZenohOptions:
    """``[remote."<component>"]`` with ``transport = "zenoh"``."""

    connect: tuple = checks.opt((), checks.endpoint_list)  # endpoints of the server
    listen: tuple = checks.opt((), checks.endpoint_list)  # default tcp/127.0.0.1:0
    key: str | None = checks.opt(None, checks.text_value)  # default formation/<system>/<instance>
    system: str | None = checks.opt(None, checks.name_value)  # default: the system's name
    mode: str = checks.opt("lockstep", checks.one_of("lockstep", "free-running"))
    timeout: float = checks.opt(1.0, checks.positive(3600.0))  # [s] no valid answer: the run stops
    max_age: float | None = checks.opt(None, checks.positive(3600.0))  # [s] free-running: older samples count
    log: str | None = checks.opt(None, checks.text_value)  # CSV of every exchanged sample
    config: str | None = checks.opt(None, checks.text_value)  # Zenoh configuration file (TLS, ACL)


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


def serve(hosts: dict, args, plans: dict) -> ZenohServer:
    """``formation serve --zenoh``: the instances behind queryables of one Zenoh peer."""
    for ep_list, opt in ((args.listen, "--listen"), (args.connect, "--connect")):
        if ep_list:
            checks.endpoints(ep_list, f"serve {opt}", BridgeError)
    checks.safe_name(args.system, "serve --system", BridgeError)
    checks.number(args.lease, "serve --lease", 0.0, 86400.0, lo_open=True, err=BridgeError)
    default_listen = [] if args.zenoh_config else ["tcp/127.0.0.1:7447"]
    server = ZenohServer(hosts, system=args.system, listen=args.listen or default_listen, connect=args.connect,
                         config_file=args.zenoh_config, lease=args.lease, free_running=args.free_running,
                         rate=args.rate, publish_variables=args.publish_variables,
                         log=SampleLog(args.log) if args.log else None)
    where = ", ".join(args.listen or default_listen) or f"the endpoints of {args.zenoh_config}"
    for n in hosts:
        print(f"serving {n} on {server.prefix(n)}/rpc at {where}"
              f"{' (free-running at %g Hz)' % args.rate if args.free_running else ''}", flush=True)
    return server


TRANSPORT = Transport("zenoh", ZenohOptions, _remote, serve, add_arguments,
                      "a component served by another process or machine over Zenoh (formation serve --zenoh)")
