"""The serving side: components behind queryables (lockstep) or on their own clock (free-running)."""

from __future__ import annotations

import json
import logging
import struct
import threading
import time

import zenoh

from ..common import BridgeError, BridgeStateError, HostedComponent, SampleLog, warn_later
from .protocol import (
    CORRUPT,
    DEFAULT_LISTEN,
    DESCRIBE,
    ERROR,
    EVAL,
    EVAL_STEP,
    EVAL_THEN_STEP,
    EXTRA,
    MALFORMED,
    OK,
    SAMPLE,
    SETUP,
    STALE,
    STEP,
    TERMINATE,
    Malformed,
    Message,
    _as_list,
    accept_sample,
    close_session,
    decode,
    encode,
    zenoh_config,
)

logger = logging.getLogger(__name__)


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
                except Malformed as exc:  # a corrupt request: the master sends it again at once
                    host.counters.reject(exc.counter, "request", exc)
                    self._reply(query, DESCRIBE, CORRUPT if exc.counter == "corrupt" else MALFORMED, 0, 0, 0.0, 0.0,
                                text=str(exc))
                    return
                host.counters.add("received")
                self._dispatch(query, name, host, m)
            except BaseException as exc:  # never let a request kill the server
                warn_later("%s: request failed: %s: %s", name, type(exc).__name__, exc)
                try:
                    self._reply(query, DESCRIBE, ERROR, 0, 0, 0.0, 0.0, text=f"{type(exc).__name__}: {exc}")
                except BaseException:
                    logger.debug("reply failed", exc_info=True)

        return handler

    def _dispatch(self, query, name, host, m: Message):
        def reply(status, values=(), text=""):
            self._reply(query, m.kind, status, m.seq, m.step, m.t, m.dt, values, text=text, session=m.session)

        handler = {DESCRIBE: self._describe, SETUP: self._setup, EXTRA: self._extra, TERMINATE: self._terminate,
                   EVAL: self._exchange, STEP: self._exchange, EVAL_STEP: self._exchange,
                   EVAL_THEN_STEP: self._exchange}.get(m.kind)
        if handler is None:
            host.counters.add("malformed")
            reply(MALFORMED, text=f"kind {m.kind} not served")
            return
        try:
            handler(query, name, host, m, reply)
        except BridgeStateError as exc:  # the request does not fit the component's state
            reply(ERROR, text=str(exc))

    def _describe(self, query, name, host, m, reply):
        reply(OK, text=json.dumps({"variables": host.describe(), "free_running": self.free_running,
                                   "rate": self.rate}))

    def _setup(self, query, name, host, m, reply):
        try:
            req = json.loads(m.text)
            args = [req[k] for k in ("start", "stop", "parameters", "inputs", "outputs")]
            if not (isinstance(args[2], dict) and isinstance(args[3], list) and isinstance(args[4], list)):
                raise ValueError("parameters must be an object, inputs and outputs lists")
        except (ValueError, KeyError, TypeError) as exc:
            host.counters.add("malformed")
            reply(MALFORMED, text=f"setup request unreadable ({type(exc).__name__}: {exc})")
            return
        if m.session == 0:
            host.counters.add("malformed")
            reply(MALFORMED, text="setup without a session id")
            return
        try:
            out = host.setup(*args, session=m.session)
        except Exception as exc:
            reply(ERROR, text=str(exc))
            return
        reply(OK, out)
        if self.free_running:
            self._start_clock(name, host, args[0])

    def _extra(self, query, name, host, m, reply):
        try:
            names = json.loads(m.text)
            out = host.extra(names if isinstance(names, list) else [], m.session)
        except Exception as exc:
            reply(ERROR, text=str(exc))
            return
        reply(OK, out)

    def _terminate(self, query, name, host, m, reply):
        host.terminate(m.session)
        reply(OK)

    def _exchange(self, query, name, host, m, reply):
        """EVAL or STEP: answered once per sequence number (a repeat, also one that arrives
        while the first is still being computed, from the cache)."""
        with host.exchange_lock:
            self._exchange_once(query, name, host, m, reply)

    def _exchange_once(self, query, name, host, m, reply):
        if host.state != "ready" or m.session != host.session:
            host._require(m.session, "step" if m.kind != EVAL else "evaluate")  # counts and explains
        cached = host.check_seq(m.seq)
        if cached is False:
            reply(STALE, text=f"sequence {m.seq} <= {host.last_seq}")
            return
        if cached is not None:
            query.reply(query.key_expr, cached)
            return
        if len(m.values) != len(host.inputs):
            host.counters.add("malformed")
            reply(MALFORMED, text=f"{len(m.values)} inputs, expected {len(host.inputs)}")
            return
        text = ""
        try:
            if m.kind == EVAL:
                out = host.evaluate(m.seq, m.step, m.t, m.values, m.session)
            elif m.kind == STEP:  # and the extras asked for, after the step
                out = host.step(m.seq, m.step, m.t, m.dt, m.values, m.session)
                names = json.loads(m.text) if m.text else None
                if isinstance(names, list) and names:
                    text = json.dumps(host.extra(names, m.session))
            elif m.kind == EVAL_THEN_STEP:  # the outputs at t answered first, the step made after
                names = json.loads(m.text) if m.text else None
                out, extras = host.eval_then(m.seq, m.step, m.t, m.dt, m.values, m.session,
                                             names if isinstance(names, list) else None)
                try:
                    text = json.dumps(extras) if extras is not None else ""
                    rep = encode(m.kind, OK, m.seq, m.step, m.t, m.dt, out, text, session=m.session)
                    host.last_seq, host.last_reply = m.seq, rep
                    host.counters.add("sent")
                    query.reply(query.key_expr, rep)
                finally:
                    host.finish_step()
                return
            else:  # EVAL_STEP: outputs at t, then after the step; the extras asked for, at t
                names = json.loads(m.text) if m.text else None
                now, nxt, extras = host.eval_step(m.seq, m.step, m.t, m.dt, m.values, m.session,
                                                  names if isinstance(names, list) else None)
                out, text = now + nxt, json.dumps(extras) if extras is not None else ""
        except Exception as exc:
            reply(ERROR, text=str(exc))
            return
        rep = encode(m.kind, OK, m.seq, m.step, m.t, m.dt, out, text, session=m.session)
        host.last_seq, host.last_reply = m.seq, rep
        host.counters.add("sent")
        query.reply(query.key_expr, rep)

    # free-running: the component runs on the server's wall clock
    def _on_input(self, name, host):
        def handler(sample):
            last = self._latest_in.get(name)
            m = accept_sample(sample.payload.to_bytes(), host.session, len(host.inputs),
                              None if last is None else last[0], host.counters)
            if m is not None:
                self._latest_in[name] = (m.seq, m.values)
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

    def stats(self) -> dict:
        """The traffic counters of every served component (printed by `formation serve` at exit)."""
        return {n: h.counters.as_dict() for n, h in self.hosts.items()}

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
            close_session(self.session)
