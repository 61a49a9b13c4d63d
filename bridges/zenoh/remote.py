"""The master side: a component served over Zenoh behind the component protocol."""

from __future__ import annotations

import json
import logging
import secrets
import threading
import time
from typing import TYPE_CHECKING

import zenoh

from cosim_core.component import Component
from cosim_core.transports import parse_options

from ..auth import Exchange, load_key, setup_key
from ..common import (
    BridgeError,
    BridgeProtocolError,
    BridgeTimeout,
    Counters,
    RemoteInputs,
    SampleLog,
    never_answered,
    retry_gaps,
    variables_from_description,
)
from .protocol import (
    CORRUPT,
    DEFAULT_LISTEN,
    DESCRIBE,
    EVAL,
    EVAL_STEP,
    EVAL_THEN_STEP,
    EXTRA,
    MALFORMED,
    OK,
    SAMPLE,
    SETUP,
    STEP,
    TERMINATE,
    Malformed,
    Unauthentic,
    accept_sample,
    acquire_session,
    authenticate,
    credentials,
    decode,
    encode,
    forged_hint,
    release_session,
)

if TYPE_CHECKING:
    from . import ZenohOptions

logger = logging.getLogger(__name__)


# --- master side ---------------------------------------------------------------------------


class ZenohRemote(RemoteInputs, Component):
    """A component served over Zenoh, behind the same protocol as a local FMU
    (options: :class:`ZenohOptions`, from ``spec.remote`` unless given)."""

    def __init__(self, name: str, spec, system_name: str = "formation", session: zenoh.Session | None = None,
                 options: ZenohOptions | None = None):
        o = options or parse_options(spec.remote or {}, f"component '{name}'", BridgeError)[1]
        self.name, self.mode, self.timeout, self.max_age = name, o.mode, o.timeout, o.max_age
        self.retry = min(o.retry, o.timeout)
        self.pipelined = o.pipelined
        self.key = o.key or f"formation/{o.system or system_name}/{name}"
        self.connect = list(o.connect)
        self._own_session = session is None
        self.config_file = o.config
        self.session = session or acquire_session(list(o.listen) or ([] if o.config else [DEFAULT_LISTEN]),
                                                  self.connect, o.config)
        self.psk = load_key(o.key_file, f"component '{name}' remote key_file", BridgeError) if o.key_file else None
        self.setup_key = setup_key(self.psk)
        self._keys = (self.setup_key, self.setup_key)  # (send, receive): the session's, from setup on
        self._exchange = None  # the key exchange of a setup under way
        self._offered: dict = {}  # replier -> the keys its setup reply derives
        self._remote_error = None  # free-running: the server stopped the session (its reason)
        self.log = SampleLog(o.log) if o.log else None
        self.counters = Counters(owner=name)
        self.seq = 0
        self.t = 0.0
        self.k = 0
        self.session_id = 0  # drawn at setup
        self.credentials = credentials(o.session, name)
        self.server_id = None  # Zenoh id of the server bound at setup
        # every queryable on the key answers (a rogue one cannot hide the server); we pick the
        # valid reply
        self._querier = self.session.declare_querier(f"{self.key}/rpc", timeout=self.retry,
                                                     target=zenoh.QueryTarget.ALL,
                                                     consolidation=zenoh.ConsolidationMode.NONE)
        # first contact: the server may still be starting, the link still coming up (Zenoh
        # retries the connection by itself): DESCRIBE again until start_timeout
        deadline = time.monotonic() + max(o.start_timeout, self.timeout)
        gaps = retry_gaps()
        while True:
            try:
                info = self._call(DESCRIBE, 0, 0.0, 0.0, [], "", what="describe")
                break
            except BridgeTimeout:
                if time.monotonic() > deadline:
                    self._close()
                    raise never_answered(self.name, 0.0, "describe", f"{self.where()}", o.start_timeout,
                                         f"is `formation serve --zenoh --system {self.key.split('/')[1]}` running "
                                         "there, and does it let this master in: TLS, access control?") from None
                self.counters.add("resent")
                time.sleep(min(next(gaps), max(0.0, deadline - time.monotonic())))
        self.variables = variables_from_description(json.loads(info[1])["variables"])
        self._pub = None
        self._sub = None
        self._latest = None
        self._latest_lock = threading.Lock()
        self._extra_plan = None  # (names, every): extras a step brings at recording instants
        self._extra_at = None  # (k, names, values) brought by the last exchange

    def where(self) -> str:
        return f"{self.key}/rpc via {', '.join(self.connect) or 'scouting'}"

    def _call(self, kind, step, t, dt, values, text="", what=""):
        """One request, answered once: sent again with the same sequence number (the server
        answers a repeat from its cache, so nothing is stepped twice) after ``retry`` seconds
        without a valid answer, or at once when every answer failed its checksum, until
        ``timeout``."""
        if kind in (EVAL, STEP, EVAL_STEP, EVAL_THEN_STEP):
            self._extra_at = None  # extras brought by an exchange hold until the next one
        self.seq += 1
        seq = self.seq
        msg = encode(kind, OK, seq, step, t, dt, values, text, session=self.session_id,
                     key=self.setup_key if kind in (DESCRIBE, SETUP) else self._keys[0])
        if self.log is not None:
            self.log.write("tx", self.name, what or str(kind), seq, step, t, values)
        deadline = time.monotonic() + self.timeout
        tries = 0
        while True:
            tries += 1
            self.counters.add("sent")
            asked = time.monotonic()
            got, refused, garbled = self._ask(msg, kind, seq, t, what)
            if got is not None:
                break
            if refused is not None:
                raise BridgeProtocolError(self.name, t, refused)
            now = time.monotonic()
            if now >= deadline:
                raise BridgeTimeout(self.name, t, f"no valid answer to {what} from {self.where()} within "
                                                  f"{self.timeout:g} s (sent {tries} times; {self._bad_counts()})")
            if not garbled:  # no route yet (a link coming back), no answer: again after the retry interval
                time.sleep(max(0.0, min(asked + self.retry, deadline) - now))
            self.counters.add("retried")
        self.counters.add("received")
        if self.log is not None:
            self.log.write("rx", self.name, what or str(kind), seq, step, t, got[0])
        return got

    def _bad_counts(self) -> str:
        c = self.counters
        return f"{c.corrupt} corrupt, {c.malformed} malformed, {c.foreign} foreign, {c.forged} forged replies so far"

    def _ask(self, msg, kind, seq, t, what):
        """One round of the querier: (values, text, replier) of the valid reply or None, the
        server's refusal or None, and whether a reply was garbled on the way (the request is
        then sent again at once)."""
        got, repliers, refused, garbled = None, set(), None, False
        for reply in self._querier.get(payload=msg):
            if reply.ok is None:
                continue
            replier = str(reply.replier_id) if reply.replier_id is not None else "?"
            if self.server_id is not None and replier != self.server_id:
                self.counters.add("foreign")  # another participant answering on our key
                continue
            payload = reply.ok.payload.to_bytes()
            try:
                m = decode(payload)
                if m.status == CORRUPT:  # our request failed the server's checksum: sent again
                    garbled = True
                    continue
                if m.seq != seq or m.kind != kind or m.session != self.session_id:
                    self.counters.add("stale" if m.seq < seq else "foreign")
                    continue
                self._authentic(payload, m, replier)
            except Unauthentic:
                self.counters.add("forged")  # said in the error, not logged too
                hint = forged_hint(kind, self.psk is not None)
                raise BridgeProtocolError(self.name, t, f"{what}: a reply on {self.where()} fails its authentication "
                                                        f"tag{hint}; stopped") from None
            except Malformed as exc:
                self.counters.reject(exc.counter, f"reply to {what}", exc)
                garbled = True
                continue
            if m.status == MALFORMED:
                self.counters.add("malformed")
                refused = refused or f"{what}: the server rejected the request: {m.text}"
                continue
            if m.status != OK:
                refused = refused or f"{what} failed on the server ({self.where()}): {m.text}"
                continue
            repliers.add(replier)
            got = (m.values, m.text, replier)
            if kind == EVAL_THEN_STEP:  # the server steps after answering: no wait for its end
                break
        if len(repliers) > 1:
            raise BridgeProtocolError(self.name, t, f"{what}: {len(repliers)} participants answer on {self.key}/rpc "
                                                    f"(Zenoh ids {', '.join(sorted(repliers))}); refusing to guess "
                                                    "which one is the server")
        return got, (refused if got is None else None), garbled

    def _authentic(self, payload, m, replier) -> None:
        """Raises :class:`Unauthentic` unless the reply's tag is right: an answer under the
        session's key (of a SETUP: the key its own offer derives; of DESCRIBE: the setup key).
        A refusal carries no value and only stops the run or sends the request again: the
        setup key is enough for it (a restarted server has no session key any more)."""
        if m.kind == SETUP and m.status == OK:
            try:
                keys = self._exchange.keys(json.loads(m.text)["auth"], self.session_id, master=True)
            except (ValueError, KeyError, TypeError):
                raise Unauthentic("the setup reply carries no key exchange offer", m) from None
            authenticate(payload, keys[1])
            self._offered[replier] = keys
        elif m.kind == DESCRIBE or m.status != OK:
            try:
                authenticate(payload, self.setup_key)
            except Unauthentic:
                if m.status == OK:
                    raise
                authenticate(payload, self._keys[1])
        else:
            authenticate(payload, self._keys[1])

    def setup(self, start_time, stop_time, parameters, inputs, outputs):
        self.t, self.k = start_time, 0
        self.inputs, self.outputs = list(inputs), list(outputs)
        self.in_values = [0.0] * len(inputs)
        self._exchange, self._offered = Exchange(self.psk), {}
        req = {"start": start_time, "stop": stop_time, "parameters": parameters, "inputs": inputs, "outputs": outputs,
               "auth": self._exchange.offer()}
        self.session_id = self.credentials or secrets.randbits(64) | 1
        self.server_id = None
        self.out_values, _, self.server_id = self._call(SETUP, 0, start_time, 0.0, [], json.dumps(req), what="setup")
        self._keys, self._exchange = self._offered[self.server_id], None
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
        with self._latest_lock:
            m = accept_sample(sample.payload.to_bytes(), self.session_id, len(self.outputs),
                              None if self._latest is None else self._latest[0], self.counters, self._keys[1])
            if m is not None and m.status != OK:
                self._remote_error = self._remote_error or m.text
            elif m is not None:
                self._latest = (m.seq, time.perf_counter(), m.t, m.values)
                if self.log is not None:
                    self.log.write("rx", self.name, "sample", m.seq, m.step, m.t, m.values)

    def get_outputs(self):
        if self.mode == "lockstep" and self._dirty and self.feedthrough:
            self.out_values = self._call(EVAL, self.k, self.t, 0.0, self.in_values, what="eval")[0]
            self._dirty = False
        return self.out_values

    def plan_extras(self, names, every):
        """The master records ``names`` every ``every`` steps: a step that reaches a recording
        instant brings them back in its reply (no exchange of their own)."""
        self._extra_plan = (list(names), every) if names else None

    def step(self, t, h):
        self.t = t
        if self.mode == "lockstep":
            plan = self._extra_plan
            want = plan[0] if plan and (self.k + 1) % plan[1] == 0 else None
            values, text, _ = self._call(STEP, self.k, t, h, self.in_values, json.dumps(want) if want else "",
                                         what="step")
            self.out_values = values
            if want and text:
                self._extra_at = (self.k, want, json.loads(text))  # read after the step, at t + h
            self._dirty = False
        else:
            if self.counters.forged or self._remote_error:
                raise BridgeProtocolError(self.name, t, f"{self.key}/out: "
                                                        + (f"the server stopped the session: {self._remote_error}"
                                                           if self._remote_error else
                                                           "a sample fails its authentication tag: someone else "
                                                           "publishes for the server; stopped"))
            self._in_seq += 1
            self._pub.put(encode(SAMPLE, OK, self._in_seq, self.k, t, h, self.in_values, session=self.session_id,
                                 key=self._keys[0]))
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

    @property
    def fusable(self) -> bool:
        """Lockstep: evaluation and step can travel in one exchange (:meth:`eval_step`)."""
        return self.mode == "lockstep"

    @property
    def deferred_step(self) -> bool:
        """The server answers with the outputs at t and steps after answering (while this
        master goes on); the outputs after the step come with the next exchange."""
        return self.mode == "lockstep" and self.pipelined

    def undefer(self) -> None:
        """Asked by a master whose plan reads the outputs after the step before the next
        exchange: the server steps first and answers with those too."""
        self.pipelined = False

    def eval_step(self, t, h, extra=None):
        """One round trip: the outputs at t with the inputs set, then the step to t + h (and,
        unless pipelined, the outputs after it); ``extra``: non-Real outputs to read at t too
        (a recording instant)."""
        self.t = t
        text = json.dumps(list(extra)) if extra else ""
        if self.pipelined:
            values, reply_text, _ = self._call(EVAL_THEN_STEP, self.k, t, h, self.in_values, text,
                                               what="evaluate, then step")
            if len(values) != len(self.outputs):
                raise BridgeProtocolError(self.name, t, f"evaluate, then step: {len(values)} values answered, "
                                                        f"expected {len(self.outputs)}")
            self.out_values = values
            self._extra_at = (self.k, list(extra), json.loads(reply_text)) if extra and reply_text else None
            self._dirty = False
            self.k += 1
            return values, None
        values, reply_text, _ = self._call(EVAL_STEP, self.k, t, h, self.in_values, text, what="evaluate and step")
        n = len(self.outputs)
        if len(values) != 2 * n:
            raise BridgeProtocolError(self.name, t, f"evaluate and step: {len(values)} values answered, "
                                                    f"expected {2 * n}")
        now, self.out_values = values[:n], values[n:]
        self._extra_at = (self.k, list(extra), json.loads(reply_text)) if extra and reply_text else None
        self._dirty = False
        self.k += 1
        return now, self.out_values

    def get_extra(self, names):
        """Non-Real outputs (alarms, flags), read at recording instants only."""
        if self.mode == "free-running":
            return [float("nan")] * len(names)
        cached = self._extra_at
        if cached is not None and cached[1] == list(names):
            return cached[2]  # brought by the last exchange, at the instant its outputs are of
        return self._call(EXTRA, self.k, self.t, 0.0, [], json.dumps(list(names)), what="get_extra")[0]

    def terminate(self):
        if self.session is None:
            return
        if self._exchange is not None:  # setup never completed: no key to terminate with (the server's lease frees it)
            self._close()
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
