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
import threading
import time
from dataclasses import dataclass, field

from orchestrator.errors import ComponentError, FormationError

logger = logging.getLogger(__name__)


class BridgeError(FormationError, RuntimeError):
    """A bridge failed (transport, protocol)."""


class BridgeTimeout(ComponentError, TimeoutError):
    """A remote participant did not answer in time."""


class BridgeProtocolError(ComponentError):
    """The remote side reported an error or answered against the protocol."""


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
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def add(self, name: str, n: int = 1) -> None:
        with self.lock:
            setattr(self, name, getattr(self, name) + n)

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("sent", "received", "malformed", "unexpected_key", "stale", "duplicate",
                                               "stale_samples", "max_age_s", "out_of_range")}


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


class HostedComponent:
    """The serving side of one component: runs any :class:`orchestrator.component.Component`
    (a local FMU, or a Python object with the same interface) for a remote master.

    Requests arrive with a sequence number; a repeated one is answered from the cache (never
    stepped twice), an older one is rejected.
    """

    def __init__(self, name: str, component, log: SampleLog | None = None):
        self.name, self.component, self.log = name, component, log
        self.counters = Counters()
        self.last_seq = -1
        self.last_reply = None
        self.inputs: list = []
        self.outputs: list = []
        self.ready = False
        self.lock = threading.Lock()

    def describe(self) -> list:
        return [dict(name=v.name, type=v.type, causality=v.causality, variability=v.variability, unit=v.unit,
                     description=v.description, vr=v.vr, depends=None if v.depends is None else list(v.depends))
                for v in self.component.variables.values()]

    def setup(self, start: float, stop: float, parameters: dict, inputs: list, outputs: list) -> list:
        with self.lock:
            if self.ready:
                self.component.terminate()
                self.ready = False
            self.component.setup(start, stop, parameters, inputs, outputs)
            self.inputs, self.outputs = list(inputs), list(outputs)
            self.last_seq, self.last_reply, self.ready = -1, None, True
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

    def evaluate(self, seq: int, step: int, t: float, inputs: list) -> list:
        with self.lock:
            self.component.set_inputs(inputs)
            out = list(self.component.get_outputs())
            self._log("eval", seq, step, t, inputs, out)
            return out

    def step(self, seq: int, step: int, t: float, dt: float, inputs: list) -> list:
        with self.lock:
            self.component.set_inputs(inputs)
            self.component.step(t, dt)
            out = list(self.component.get_outputs())
            self._log("step", seq, step, t, inputs, out)
            return out

    def _log(self, kind, seq, step, t, inputs, outputs):
        if self.log is not None:
            self.log.write("rx", self.name, kind, seq, step, t, inputs)
            self.log.write("tx", self.name, kind, seq, step, t, outputs)

    def terminate(self):
        with self.lock:
            if self.ready:
                self.component.terminate()
                self.ready = False


class RemoteInputs:
    """What the remote components (Zenoh, CAN) share on the master side: inputs held until the
    next exchange, and whether an output read needs an exchange (direct feedthrough)."""

    in_values: list
    _dirty: bool = False

    def set_inputs(self, values, which=None):
        if which is None:
            self.in_values = list(values)
        else:
            for i in which:
                self.in_values[i] = values[i]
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
    from orchestrator.component import VarInfo

    return {r["name"]: VarInfo(r["name"], r["type"], r["causality"], r["variability"], r["unit"], r["description"],
                               r["vr"], None if r["depends"] is None else tuple(r["depends"])) for r in rows}
