"""The serving side: components behind queryables (lockstep) or on their own clock (free-running)."""

from __future__ import annotations

import json
import logging
import struct
import threading
import time

import zenoh

from ..auth import Exchange, parse_offer, setup_key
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
    Unauthentic,
    _as_list,
    accept_sample,
    close_session,
    decode,
    encode,
    refuse_exposed,
    warn_exposed,
    zenoh_config,
)

logger = logging.getLogger(__name__)

_KIND_NAMES = {DESCRIBE: "describe", SETUP: "setup", EVAL: "evaluate", STEP: "step", TERMINATE: "terminate",
               EXTRA: "get_extra", EVAL_STEP: "evaluate and step", EVAL_THEN_STEP: "evaluate, then step"}


# --- serving side --------------------------------------------------------------------------


class _Keys:
    """A served component's session keys (:mod:`bridges.auth`): of ``session``, set up with
    the offer whose nonce is ``nonce``, answered with ``reply``."""

    def __init__(self, session, send, recv, nonce, reply):
        self.session, self.send, self.recv, self.nonce, self.reply = session, send, recv, nonce, reply


class ZenohServer:
    """Serves components over Zenoh: lockstep (queryable) or free-running (own clock).

    ``psk``: the shared key of a key file (:func:`bridges.auth.load_key`); without one, a
    server whose endpoints reach beyond loopback refuses to start unless ``open_link``."""

    def __init__(self, hosts: dict, system: str = "formation", listen=None, connect=None,
                 free_running: bool = False, rate: float = 100.0, publish_variables: bool = False,
                 log: SampleLog | None = None, session: zenoh.Session | None = None, config_file=None,
                 lease: float = 10.0, psk: bytes | None = None, open_link: bool = False):
        self.hosts = {n: (h if isinstance(h, HostedComponent) else HostedComponent(n, h, log, lease))
                      for n, h in hosts.items()}
        self.system, self.free_running, self.rate = system, free_running, rate
        self.publish_variables = publish_variables
        self.psk, self.setup_key = psk, setup_key(psk)
        self._keys: dict = {}  # component -> _Keys of its bound session
        self._offers: dict = {}  # component -> nonces of the setups it has seen (a replay is refused)
        self._own = session is None
        if session is None:
            try:
                config = zenoh_config(_as_list(listen) or ([] if config_file else [DEFAULT_LISTEN]),
                                      _as_list(connect), config_file, warn=False)
                refuse_exposed(config, psk is not None, open_link, "serve")
                warn_exposed(config)
                session = zenoh.open(config)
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
        query.reply(query.key_expr, encode(*args, key=kw.pop("key", self.setup_key), **kw))

    def _recv_key(self, name, m: Message):
        """The key a request's tag is checked with: the setup key for DESCRIBE and SETUP, the
        bound session's for its requests; None (not checked) for another session's, which
        are refused as foreign."""
        if m.kind in (DESCRIBE, SETUP):
            return self.setup_key
        keys = self._keys.get(name)
        return keys.recv if keys is not None and m.session == keys.session else None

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
                    m = decode(buf, key=lambda h: self._recv_key(name, h))
                except Unauthentic as exc:
                    self._forged(query, name, host, exc)
                    return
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

    def _forged(self, query, name, host, exc: Unauthentic) -> None:
        """A request whose tag is wrong: refused and counted; one of the bound session (or a
        SETUP in its name) closes that session, whose master then stops with the reason."""
        m = exc.message
        host.counters.reject("forged", f"request ({_KIND_NAMES.get(m.kind, m.kind)}, seq {m.seq})", exc)
        keys = self._keys.get(name)
        if m.kind == SETUP and self.psk is not None:
            text = "setup refused: its authentication tag does not match this server's key file"
        else:
            text = f"{_KIND_NAMES.get(m.kind, m.kind)} refused: its authentication tag does not match"
            if keys is not None and m.session == keys.session:
                host.compromise("session closed: a request with its id and a wrong authentication tag arrived "
                                "(someone else knows the session id, or the link changed a message past its "
                                "checksum)")
        self._reply(query, m.kind, ERROR, m.seq, m.step, m.t, m.dt, text=text, session=m.session)

    def _dispatch(self, query, name, host, m: Message):
        keys = self._keys.get(name)
        bound = keys is not None and m.session == keys.session and m.kind not in (DESCRIBE, SETUP)
        key = keys.send if bound else self.setup_key

        def reply(status, values=(), text=""):
            self._reply(query, m.kind, status, m.seq, m.step, m.t, m.dt, values, text=text, session=m.session,
                        key=key)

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
            ex, ex_offer = Exchange(self.psk), req.get("auth")
            nonce = parse_offer(ex_offer)[1]
        except ValueError:
            host.counters.add("malformed")
            reply(MALFORMED, text="setup without a key exchange offer")
            return
        keys = self._keys.get(name)
        if keys is not None and keys.session == m.session and keys.nonce == nonce:  # sent again: answered again
            host.counters.add("duplicate")
            query.reply(query.key_expr, keys.reply)
            return
        seen = self._offers.setdefault(name, set())
        if nonce in seen:
            host.counters.add("replayed")
            reply(ERROR, text="setup refused: this key exchange offer was used before (a replayed setup)")
            return
        try:
            send, recv = ex.keys(ex_offer, m.session, master=False)
            out = host.setup(*args, session=m.session)
        except Exception as exc:
            reply(ERROR, text=str(exc))
            return
        if len(seen) > 4096:
            seen.clear()  # a bound on memory; an offer is 128 random bits, never drawn twice
        seen.add(nonce)
        rep = encode(m.kind, OK, m.seq, m.step, m.t, m.dt, out, json.dumps({"auth": ex.offer()}), session=m.session,
                     key=send)
        self._keys[name] = _Keys(m.session, send, recv, nonce, rep)
        query.reply(query.key_expr, rep)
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
                    rep = encode(m.kind, OK, m.seq, m.step, m.t, m.dt, out, text, session=m.session,
                                 key=self._keys[name].send)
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
        rep = encode(m.kind, OK, m.seq, m.step, m.t, m.dt, out, text, session=m.session, key=self._keys[name].send)
        host.last_seq, host.last_reply = m.seq, rep
        host.counters.add("sent")
        query.reply(query.key_expr, rep)

    # free-running: the component runs on the server's wall clock
    def _on_input(self, name, host):
        def handler(sample):
            last = self._latest_in.get(name)
            keys = self._keys.get(name)
            forged = host.counters.forged
            m = accept_sample(sample.payload.to_bytes(), host.session, len(host.inputs),
                              None if last is None else last[0], host.counters, b"" if keys is None else keys.recv)
            if host.counters.forged > forged:
                host.compromise("session closed: an input sample with its id and a wrong authentication tag arrived")
            if m is not None and m.status == OK:
                self._latest_in[name] = (m.seq, m.values)
        return handler

    def _start_clock(self, name, host, t0):
        pub = self.session.declare_publisher(f"{self.prefix(name)}/out")
        var_pubs = ([self.session.declare_publisher(f"{self.prefix(name)}/var/{v}") for v in host.outputs]
                    if self.publish_variables else [])

        def loop():
            dt, k, t = 1.0 / self.rate, 0, t0
            wall0 = time.perf_counter()
            key = self._keys[name].send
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
                    if host.compromised is None:
                        logger.exception("%s: free-running step failed", name)
                    break
                pub.put(encode(SAMPLE, OK, k, k, t, dt, out, session=host.session, key=key))
                for p, v in zip(var_pubs, out):
                    p.put(struct.pack("<d", v))
                host.counters.add("sent")
                k += 1
                t = t0 + k * dt
                delay = wall0 + k * dt - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
            if host.compromised is not None:  # the master stops with the reason
                pub.put(encode(SAMPLE, ERROR, k, k, t, dt, text=host.compromised, session=host.session, key=key))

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
