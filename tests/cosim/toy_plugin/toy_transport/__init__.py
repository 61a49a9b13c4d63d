"""A toy transport, installed as a plugin by tests/cosim/test_plugins.py: the component runs in a
thread of this process and every value crosses a queue, as if it were remote. It implements
the minimal component contract (cosim_core/protocol.py); ``capabilities = [...]``
switches on optional ones: ``split_reads`` (with the methods it promises), ``lazy_outputs``,
``typed``, ``fusable`` (evaluate and step in one exchange), ``deferred_step`` (answer before
the step, the outputs after it with the next exchange; with ``undefer``)."""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass

from cosim_core import checks
from cosim_core.component import Component, LocalFMU
from cosim_core.transports import Transport

CAPABILITIES = ("split_reads", "lazy_outputs", "typed", "fusable", "deferred_step")


def _capabilities(v, where, err):
    if not isinstance(v, list | tuple) or any(c not in CAPABILITIES for c in v):
        raise err(f"{where}: expected a list of {', '.join(CAPABILITIES)}, got {v!r}")
    return tuple(v)


@dataclass(frozen=True)
class ToyOptions:
    delay_steps: int = checks.opt(0, lambda v, where, err: checks.integer(v, where, 0, 0, err))
    capabilities: tuple = checks.opt((), _capabilities)


class ToyRemote(Component):
    """The component (a local FMU) in a worker thread; calls go through queues."""

    def __init__(self, name, spec, options):
        self.name, self.options = name, options
        for cap in options.capabilities:
            setattr(self, cap, True)
        self.methods = set()  # what the master called
        self._fmu = LocalFMU(name, spec.source)
        self.variables = self._fmu.variables
        self.calls = 0
        self._extra_at = None  # (names, values) brought by the last exchange (ToyFused), at its instant
        self._rq, self._aq = queue.Queue(), queue.Queue()
        self._worker = threading.Thread(target=self._serve, daemon=True)
        self._worker.start()

    def _serve(self):
        while True:
            method, args = self._rq.get()
            if method is None:
                return
            try:
                fn = args[0] if method == "eval_step" else getattr(self._fmu, method)
                self._aq.put((True, fn() if method == "eval_step" else fn(*args)))
            except BaseException as exc:
                self._aq.put((False, exc))

    def _call(self, method, *args):
        if method != "get_extra":
            self._extra_at = None  # extras brought by an exchange hold until the next call
        self.calls += 1
        self.methods.add(method)
        self._rq.put((method, args))
        ok, value = self._aq.get()
        if not ok:
            raise value
        return value

    def setup(self, start_time, stop_time, parameters, inputs, outputs):
        self._call("setup", start_time, stop_time, parameters, inputs, outputs)

    def set_inputs(self, values, which=None):
        self._call("set_inputs", list(values), which)

    def step(self, t, h):
        self._call("step", t, h)

    def get_outputs(self):
        return list(self._call("get_outputs"))

    def get_extra(self, names):
        if self._extra_at is not None and self._extra_at[0] == list(names):
            return self._extra_at[1]
        return self._call("get_extra", names)

    def terminate(self):
        if self._worker.is_alive():
            self._call("terminate")
            self._rq.put((None, ()))
            self._worker.join()

    def stats(self):
        return {"transport": "toy", "calls": self.calls, "methods": sorted(self.methods)}


class ToySplit(ToyRemote):
    """The methods ``split_reads`` promises (cosim_core.protocol.SplitReads)."""

    def get_state_outputs(self):
        return list(self._call("get_state_outputs"))

    def get_range(self, a, b):
        return list(self._call("get_range", a, b))


class ToyFused(ToyRemote):
    """The method ``fusable`` promises (cosim_core.protocol.EvalStep), and with
    ``deferred_step`` an answer before the step (DeferredStep, Undefer)."""

    def __init__(self, name, spec, options):
        super().__init__(name, spec, options)
        self.fusable = True
        self._defer = "deferred_step" in options.capabilities

    def undefer(self):
        self.methods.add("undefer")
        self._defer = False

    def eval_step(self, t, h, extra=None):
        defer, fmu = self._defer, self._fmu

        def exchange():  # one request: the outputs (and extras) at t, the step, maybe the outputs after it
            now = list(fmu.get_outputs())
            extras = list(fmu.get_extra(extra)) if extra else None
            fmu.step(t, h)
            return now, extras, None if defer else list(fmu.get_outputs())
        now, extras, after = self._call("eval_step", exchange)
        self._extra_at = (list(extra), extras) if extra else None
        return now, after


def _remote(name, spec, system_name, options, index):
    caps = options.capabilities
    kind = ToyFused if {"fusable", "deferred_step"} & set(caps) else ToySplit if "split_reads" in caps else ToyRemote
    return kind(name, spec, options)


TRANSPORT = Transport("toy", ToyOptions, _remote,
                      description="a component behind queues in a thread (a test plugin)")
