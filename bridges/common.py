"""What the Zenoh and CAN bridges share: the hosted-component side, sample logs, counters,
errors. One mechanism, two transports.

Policy for bad traffic (both transports):
- a malformed message (wrong size, magic, version, kind, key) is rejected and counted; the run
  goes on;
- a message with an unexpected sequence number (duplicate or older than the last one) is
  rejected and counted; a lockstep server answers a repeated step request with its cached
  reply instead of stepping twice; the run goes on;
- an error reported by the remote side, or no valid answer within the timeout, stops the run
  with one error naming the component and the simulation time; the results up to then are
  written.
"""

from __future__ import annotations

import csv
import logging
import queue
import threading
import time
from dataclasses import dataclass, field, fields

from cosim_core.errors import ComponentError, FormationError

logger = logging.getLogger(__name__)


class BridgeError(FormationError, RuntimeError):
    """A bridge failed (transport, protocol)."""


class BridgeTimeout(ComponentError, TimeoutError):
    """A remote participant did not answer in time."""


class BridgeProtocolError(ComponentError):
    """The remote side reported an error or answered against the protocol."""


class BridgeNeverAnswered(BridgeTimeout):
    """The other side never answered during start-up (``start_timeout``): not up, not on this
    link, or a wrong address; told apart from a participant that stopped answering."""


START_TIMEOUT = 30.0  # [s] default start_timeout: how long start-up waits for a separately started process
RETRY_S = (0.25, 2.0)  # [s] start-up: the first request sent again after 0.25 s, then twice as late, at most 2 s


def retry_gaps():
    """The gaps between start-up requests to a side that has not answered yet: 0.25, 0.5, 1,
    2, 2, ... s (quick to see a side come up, no flood of a slow one)."""
    gap = RETRY_S[0]
    while True:
        yield gap
        gap = min(2 * gap, RETRY_S[1])


def never_answered(component: str, t: float, what: str, where: str, start_timeout: float,
                   hint: str = "is it running there?") -> BridgeNeverAnswered:
    """The error of a start-up that timed out (one wording for every transport)."""
    return BridgeNeverAnswered(component, t, f"{where} never answered {what} within start_timeout "
                                             f"{start_timeout:g} s ({hint})")


@dataclass
class Counters:
    """Traffic statistics of one remote component (reported in the run summary)."""

    sent: int = 0
    received: int = 0
    malformed: int = 0
    unexpected_key: int = 0
    stale: int = 0
    duplicate: int = 0
    stale_samples: int = 0  # free-running: steps that used a sample older than max_age
    max_age_s: float = 0.0
    out_of_range: int = 0  # CAN: values outside the DBC range
    foreign: int = 0  # traffic of another session or participant, refused
    out_of_order: int = 0  # requests the component's state does not allow, refused
    saturated: int = 0  # ODrive: torque commands clipped to the axis's torque limit
    resent: int = 0  # start-up requests sent again before the other side answered
    corrupt: int = 0  # messages that failed their checksum (bridges.integrity), dropped
    forged: int = 0  # messages whose checksum held and whose authentication tag did not (bridges.auth), refused
    replayed: int = 0  # Zenoh: a SETUP seen before (its key exchange offer), refused
    retried: int = 0  # lockstep requests sent again (same sequence number): no valid answer within `retry`
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)
    owner: str = field(default="", repr=False, compare=False)  # named in the log lines

    def add(self, name: str, n: int = 1) -> None:
        with self.lock:
            setattr(self, name, getattr(self, name) + n)

    def reject(self, name: str, what: str, reason) -> None:
        """A message refused and counted under ``name`` (malformed, corrupt); logged: the first
        5 of each kind, then every 1000th (a flood does not fill the log)."""
        with self.lock:
            n = getattr(self, name) + 1
            setattr(self, name, n)
        if n <= 5 or n % 1000 == 0:
            warn_later("%s: %s message %s dropped (%s; %d so far)", self.owner or "bridge", name, what, reason, n)

    def as_dict(self) -> dict:
        """Every counter (the fields compared, not the lock or the owner)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.compare}


_LATER: queue.SimpleQueue = queue.SimpleQueue()
_LATER_THREAD: list = []


def warn_later(msg: str, *args) -> None:
    """A warning logged by a thread of its own, from Zenoh and CAN callbacks. Its arguments are
    turned into text here: an exception kept in a log record keeps its traceback's frames
    alive, and with them the Zenoh query being answered, whose get then never ends."""
    _LATER.put((msg, tuple(a if isinstance(a, int | float | str) else str(a) for a in args)))
    if not _LATER_THREAD:
        with _LATER_LOCK:
            if not _LATER_THREAD:
                th = threading.Thread(target=_log_later, daemon=True, name="bridge warnings")
                _LATER_THREAD.append(th)
                th.start()


def _log_later() -> None:
    while True:
        msg, args = _LATER.get()
        logger.warning(msg, *args)


_LATER_LOCK = threading.Lock()


class SampleLog:
    """Every exchanged sample with logical and wall time, as CSV:
    wall_time, direction (tx/rx), component, kind, seq, step, t, values..."""

    def __init__(self, path):
        self._f = open(path, "w", newline="")
        self._w = csv.writer(self._f)
        self._w.writerow(["wall_time", "direction", "component", "kind", "seq", "step", "t", "values"])
        self._lock = threading.Lock()

    def write(self, direction: str, component: str, kind: str, seq: int, step: int, t: float, values) -> None:
        with self._lock:
            self._w.writerow([f"{time.time():.6f}", direction, component, kind, seq, step, repr(t),
                              " ".join(repr(float(v)) for v in values)])

    def close(self) -> None:
        with self._lock:
            self._f.close()


class BridgeStateError(BridgeError):
    """A request that the hosted component's state does not allow (answered, never a crash)."""


class HostedComponent:
    """The serving side of one component: runs any :class:`cosim_core.component.Component`
    (a local FMU, or a Python object with the same interface) for a remote master.

    States: ``idle`` (not set up, or terminated) -> ``ready`` (set up; evaluate, step, extra)
    -> ``idle`` (terminate). A request the state does not allow raises
    :class:`BridgeStateError` (the transports answer it as an error), so a freed component is
    never called. A setup binds the component to the caller's ``session`` (0: transports
    without sessions): requests of another session are refused until that session terminates
    or stays silent for ``lease`` seconds.

    Requests arrive with a sequence number; a repeated one is answered from the cache (never
    stepped twice), an older one is rejected.
    """

    def __init__(self, name: str, component, log: SampleLog | None = None, lease: float = 10.0):
        self.name, self.component, self.log = name, component, log
        self.counters = Counters(owner=name)
        self.exchange_lock = threading.Lock()  # one exchange at a time: a repeat waits, then gets the cached reply
        self.last_seq = -1
        self.last_reply = None
        self.inputs: list = []
        self.outputs: list = []
        self.state = "idle"
        self.session = 0
        self.lease = lease
        self._last_seen = 0.0
        self.lock = threading.Lock()
        self.deferred_error = None  # the failure of a step made after its exchange was answered
        self.compromised = None  # why the session was closed: a request of it failed its authentication
        self._pending_step = None

    @property
    def ready(self) -> bool:
        return self.state == "ready"

    def describe(self) -> list:
        return [dict(name=v.name, type=v.type, causality=v.causality, variability=v.variability, unit=v.unit,
                     description=v.description, vr=v.vr, depends=None if v.depends is None else list(v.depends))
                for v in self.component.variables.values()]

    def _require(self, session: int, what: str) -> None:
        """Called with the lock held: the state allows ``what`` for ``session``."""
        if self.deferred_error is not None:  # a step made after its answer failed: said now
            error, self.deferred_error = self.deferred_error, None
            raise BridgeStateError(f"{self.name}: {what} refused: {error}")
        if self.compromised is not None and session == self.session:
            raise BridgeStateError(f"{self.name}: {what} refused: {self.compromised}")
        if self.state != "ready":
            self.counters.add("out_of_order")
            raise BridgeStateError(f"{self.name}: {what} refused: the component is not set up (state {self.state})")
        if session != self.session:
            self.counters.add("foreign")
            raise BridgeStateError(f"{self.name}: {what} refused: the component serves another master's session")
        self._last_seen = time.monotonic()

    def setup(self, start: float, stop: float, parameters: dict, inputs: list, outputs: list,
              session: int = 0) -> list:
        with self.lock:
            if self.state == "ready" and session != self.session:
                idle = time.monotonic() - self._last_seen
                if idle < self.lease:
                    self.counters.add("foreign")
                    raise BridgeStateError(f"{self.name}: setup refused: bound to another master's session, active "
                                           f"{idle:.1f} s ago (lease {self.lease:g} s)")
                warn_later("%s: session silent for %.1f s (lease %g s): a new master takes it over", self.name,
                               idle, self.lease)
            if self.state == "ready":
                self.state = "idle"
                self.component.terminate()
            self.component.setup(start, stop, parameters, inputs, outputs)
            self.inputs, self.outputs = list(inputs), list(outputs)
            self.last_seq, self.last_reply, self.compromised = -1, None, None
            self.state, self.session, self._last_seen = "ready", session, time.monotonic()
            return list(self.component.get_outputs())

    def check_seq(self, seq: int):
        """None if ``seq`` is new; else the cached reply (duplicate) or False (stale)."""
        if seq > self.last_seq:
            return None
        if seq == self.last_seq and self.last_reply is not None:
            self.counters.add("duplicate")
            return self.last_reply
        self.counters.add("stale")
        return False

    def evaluate(self, seq: int, step: int, t: float, inputs: list, session: int = 0) -> list:
        with self.lock:
            self._require(session, "evaluate")
            self.component.set_inputs(inputs)
            out = list(self.component.get_outputs())
            self._log("eval", seq, step, t, inputs, out)
            return out

    def step(self, seq: int, step: int, t: float, dt: float, inputs: list, session: int = 0) -> list:
        with self.lock:
            self._require(session, "step")
            self.component.set_inputs(inputs)
            self.component.step(t, dt)
            out = list(self.component.get_outputs())
            self._log("step", seq, step, t, inputs, out)
            return out

    def eval_step(self, seq: int, step: int, t: float, dt: float, inputs: list, session: int = 0,
                  extra: list | None = None) -> tuple[list, list, list | None]:
        """Evaluate at t and step to t + dt in one exchange: (outputs at t, outputs at t + dt,
        the ``extra`` outputs at t or None)."""
        with self.lock:
            self._require(session, "evaluate and step")
            self.component.set_inputs(inputs)
            now = list(self.component.get_outputs())
            extras = list(self.component.get_extra(extra)) if extra else None
            self.component.step(t, dt)
            parts = getattr(self.component, "parts", None)
            if parts and parts[0] < len(now):
                # the master reads only the state-only outputs (they come first) of the values
                # after the step; the others are evaluated again at its next stage: not computed
                # here, the ones at t stand in
                nxt = list(self.component.get_state_outputs()) + now[parts[0]:]
            else:
                nxt = list(self.component.get_outputs())
            self._log("eval_step", seq, step, t, inputs, now + nxt)
            return now, nxt, extras

    def eval_then(self, seq: int, step: int, t: float, dt: float, inputs: list, session: int = 0,
                  extra: list | None = None):
        """Evaluate at t (outputs, the ``extra`` outputs or None) and return with the lock held;
        the caller answers, then calls :meth:`finish_step` (always), which steps to t + dt and
        releases the lock. A failure of that step is the error of the next request."""
        self.lock.acquire()
        try:
            self._require(session, "evaluate and step")
            self.component.set_inputs(inputs)
            now = list(self.component.get_outputs())
            extras = list(self.component.get_extra(extra)) if extra else None
            self._log("eval_then_step", seq, step, t, inputs, now)
        except BaseException:
            self.lock.release()
            raise
        self._pending_step = (t, dt)
        return now, extras

    def finish_step(self) -> None:
        try:
            t, dt = self._pending_step
            self._pending_step = None
            self.component.step(t, dt)
        except Exception as exc:
            warn_later("%s: the step from t=%g failed after its answer: %s", self.name, t, exc)
            self.deferred_error = f"the step from t={t:g} failed: {exc}"
        finally:
            self.lock.release()

    def extra(self, names: list, session: int = 0) -> list:
        with self.lock:
            self._require(session, "get_extra")
            return list(self.component.get_extra(names))

    def _log(self, kind, seq, step, t, inputs, outputs):
        if self.log is not None:
            self.log.write("rx", self.name, kind, seq, step, t, inputs)
            self.log.write("tx", self.name, kind, seq, step, t, outputs)

    def compromise(self, reason: str) -> None:
        """Close the bound session: a request with its id failed its authentication tag, so
        someone else knows the id; every later request of it is refused with ``reason``."""
        with self.lock:
            if self.compromised is None:
                warn_later("%s: %s", self.name, reason)
            self.compromised = reason
            if self.state == "ready":  # free for another master at once
                self.state = "idle"
                self.component.terminate()

    def terminate(self, session: int | None = None):
        """End the session (``session`` None: the server shuts down, whoever is bound)."""
        with self.lock:
            if session is not None:
                self._require(session, "terminate")
            if self.state == "ready":
                self.state = "idle"
                self.component.terminate()


class RemoteInputs:
    """What the remote components (Zenoh, CAN) share on the master side: inputs held until the
    next exchange, and whether an output read needs an exchange (direct feedthrough)."""

    in_values: list
    _dirty: bool = False

    def set_inputs(self, values, which=None):
        if which is None:
            self.in_values = list(values)
        else:
            for i, value in zip(which, values):
                self.in_values[i] = value
        self._dirty = True

    @staticmethod
    def has_feedthrough(variables: dict, inputs: list, outputs: list) -> bool:
        """True if one of ``outputs`` depends directly on one of ``inputs``."""
        deps = set()
        for o in outputs:
            d = variables[o].depends
            deps.update(inputs if d is None else d)
        return bool(deps & set(inputs))


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now (for loopback endpoints of tests and benchmarks)."""
    import socket

    with socket.socket() as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


def variables_from_description(rows: list) -> dict:
    from cosim_core.component import VarInfo

    return {r["name"]: VarInfo(r["name"], r["type"], r["causality"], r["variability"], r["unit"], r["description"],
                               r["vr"], None if r["depends"] is None else tuple(r["depends"])) for r in rows}
