"""Fixed-step co-simulation master over the component protocol.

Orderings:
- ``jacobi`` (default): at each communication point t_k every component's outputs are read,
  direct-feedthrough outputs are then resolved in dependency order (set inputs, read outputs),
  every input is set and all components step from t_k to t_k + h. Every component sees its
  inputs at t_k: the sample-and-hold semantics of :mod:`formation_law.direct`.
- ``gauss-seidel``: components step one after the other (feedthrough order first); each reads
  the outputs its predecessors produced in the same macro step.

Value references are resolved once at setup; the loop moves plain lists of floats.
"""

from __future__ import annotations

import logging
import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

from . import interrupt
from .component import Component
from .errors import (
    ComponentError,
    DivergenceError,
    FormationError,
    ResultsError,
    RunInterrupted,
    SystemDescriptionError,
)
from .system import System, check, evaluation_stages

logger = logging.getLogger(__name__)

ORDERINGS = ("jacobi", "gauss-seidel")


@dataclass
class Result:
    columns: list  # "time", then "<component>.<variable>"
    data: np.ndarray  # rows: recording instants
    error: Exception | None = None
    wall_time: float = 0.0
    steps: int = 0
    stats: dict = field(default_factory=dict)

    def column(self, name: str) -> np.ndarray:
        try:
            return self.data[:, self.columns.index(name)]
        except ValueError:
            raise KeyError(f"no recorded column {name!r}") from None

    @property
    def time(self) -> np.ndarray:
        return self.data[:, 0]


class Master:
    def __init__(self, system: System, components: dict, step: float, start: float = 0.0, stop: float = 150.0,
                 ordering: str = "jacobi", record="all", record_interval: float | None = None,
                 realtime: float | None = None):
        if ordering not in ORDERINGS:
            raise SystemDescriptionError(f"ordering: expected one of {ORDERINGS}, got {ordering!r}")
        if not (step > 0 and stop > start):
            raise SystemDescriptionError(f"step/time: need step > 0 and stop > start, got step={step}, "
                                         f"start={start}, stop={stop}")
        self.system, self.h, self.t0, self.t1, self.ordering = system, step, start, stop, ordering
        if realtime is not None and not realtime > 0:
            raise SystemDescriptionError(f"realtime: expected a factor > 0, got {realtime!r}")
        self.realtime = realtime  # None: as fast as possible; 1.0: each step paced to the wall clock
        self.names = list(system.components)
        missing = [n for n in self.names if n not in components]
        if missing:
            raise SystemDescriptionError(f"no component instance for {missing}")
        self.comps: list[Component] = [components[n] for n in self.names]
        self.variables = {n: components[n].variables for n in self.names}
        check(system, self.variables)
        self.n_steps = int(round((stop - start) / step))
        rec_every = 1 if record_interval is None else max(1, int(round(record_interval / step)))
        self.rec_every = rec_every
        self._plan(record)

    def _plan(self, record):
        idx = {n: i for i, n in enumerate(self.names)}
        inputs = {n: [] for n in self.names}
        outputs = {n: [] for n in self.names}
        for c in self.system.connections:
            inputs[c.dst[0]].append(c.dst[1])
            if c.src[1] not in outputs[c.src[0]]:
                outputs[c.src[0]].append(c.src[1])
        extra = {n: [] for n in self.names}
        if record == "all":
            record = [(n, v) for n in self.names for v, info in self.variables[n].items() if info.causality == "output"]
        for comp, var in record:
            info = self.variables.get(comp, {}).get(var)
            if info is None or info.causality != "output":
                raise SystemDescriptionError(f"record: no output '{var}' in component '{comp}'")
            if info.type == "Real":
                if var not in outputs[comp]:
                    outputs[comp].append(var)
            else:
                extra[comp].append(var)
        self.inputs, self.outputs, self.extra = inputs, outputs, extra
        self.record = [(n, v) for n, v in record]
        # routes: per component, (source component index, source output position) per input
        self.routes = []
        for n in self.names:
            r = []
            for inp in inputs[n]:
                c = next(c for c in self.system.connections if c.dst == (n, inp))
                r.append((idx[c.src[0]], outputs[c.src[0]].index(c.src[1])))
            self.routes.append(r)
        self.stages = [idx[n] for n in evaluation_stages(self.system, self.variables, self.names)]
        staged = set(self.stages)
        # Gauss-Seidel: components in the order of their last feedthrough stage (the signal flow:
        # controller, attacker, plant), then those without feedthrough
        last = list(dict.fromkeys(reversed(self.stages)))[::-1]
        self.gs_order = last + [i for i in range(len(self.names)) if i not in staged]
        self._rec_map = []  # (component index, kind, position)
        for comp, var in self.record:
            ci = idx[comp]
            if var in self.extra[comp]:
                self._rec_map.append((ci, 1, self.extra[comp].index(var)))
            else:
                self._rec_map.append((ci, 0, self.outputs[comp].index(var)))
        self.columns = ["time"] + [f"{c}.{v}" for c, v in self.record]

    def setup(self, parameters: dict | None = None):
        """Set every component up (signals deferred as in :meth:`run`: a Ctrl-C here raises
        RunInterrupted once the component being set up is done)."""
        parameters = parameters or {}
        with interrupt.guard():
            for n, comp in zip(self.names, self.comps):
                params = {**self.system.components[n].parameters, **parameters.get(n, {})}
                comp.setup(self.t0, self.t1, params, self.inputs[n], self.outputs[n])
                if interrupt.pending() is not None:
                    raise RunInterrupted(f"stopped by {interrupt.describe(interrupt.pending())} during setup "
                                         f"(at component '{n}')", interrupt.pending())

    def _row(self, t, outs):
        extras = {}
        row = [t]
        for ci, kind, p in self._rec_map:
            if kind == 0:
                row.append(outs[ci][p])
            else:
                if ci not in extras:
                    extras[ci] = self.comps[ci].get_extra(self.extra[self.names[ci]])
                row.append(extras[ci][p])
        return row

    def run(self, progress=None, sink=None) -> Result:
        """Run from start to stop. Never raises for a failure during the run: the Result holds
        the rows up to the failure and the error (see :func:`run_or_raise`).

        ``sink``: an object with ``write(rows)`` that receives the recorded rows while the run
        goes (every :data:`FLUSH_ROWS` rows and at the end), so they reach disk as computed.
        SIGINT/SIGTERM stop the run at the next communication point (:mod:`.interrupt`)."""
        with interrupt.guard():
            return self._run(progress, sink)

    def _run(self, progress, sink) -> Result:
        comps, routes, h, t0 = self.comps, self.routes, self.h, self.t0
        rows, error, k, flushed = [], None, 0, 0
        wall = _time.perf_counter()
        pace = self.h / self.realtime if self.realtime else None
        starts, overruns = [], 0
        pending = interrupt.pending
        try:
            outs = [c.get_outputs() for c in comps]
            for k in range(self.n_steps + 1):
                t = t0 + k * h
                if pending() is not None:
                    raise RunInterrupted(f"run stopped by {interrupt.describe(pending())} at t={t:.6g} s",
                                         pending())
                if self.ordering == "jacobi":
                    for ci in self.stages:
                        comps[ci].set_inputs([outs[s][p] for s, p in routes[ci]])
                        outs[ci] = comps[ci].get_outputs()
                if k % self.rec_every == 0:
                    rows.append(self._row(t, outs))
                    if not math.isfinite(sum(rows[-1])):
                        bad = next(self.columns[j] for j, x in enumerate(rows[-1]) if not math.isfinite(x))
                        raise DivergenceError(bad.split(".")[0], t, f"{bad} is not finite: the formation diverged")
                    if sink is not None and len(rows) - flushed >= FLUSH_ROWS:
                        _write(sink, rows[flushed:])
                        flushed = len(rows)
                if k == self.n_steps:
                    break
                if self.ordering == "jacobi":
                    for ci, c in enumerate(comps):
                        c.set_inputs([outs[s][p] for s, p in routes[ci]])
                    for c in comps:
                        c.step(t, h)
                    for ci, c in enumerate(comps):
                        outs[ci] = c.get_outputs()
                else:
                    for ci in self.gs_order:
                        comps[ci].set_inputs([outs[s][p] for s, p in routes[ci]])
                        comps[ci].step(t, h)
                        outs[ci] = comps[ci].get_outputs()
                if pace is not None:
                    target = wall + (k + 1) * pace
                    now = _time.perf_counter()
                    if now > target:
                        overruns += 1
                    else:
                        if target - now > 0.002:
                            _time.sleep(target - now - 0.001)
                        while _time.perf_counter() < target:
                            pass
                    starts.append(_time.perf_counter())
                if progress is not None and k % 100 == 0:
                    progress(k, self.n_steps)
        except RunInterrupted as exc:
            error = exc
        except KeyboardInterrupt:  # raised inside a component (guarded runs defer signals instead)
            error = RunInterrupted(f"run stopped by the user at t={t0 + k * h:.6g} s")
        except FormationError as exc:
            error = exc
        except Exception as exc:  # a component implementation's own bug: still keep the results
            error = ComponentError("?", t0 + k * h, f"{type(exc).__name__}: {exc}")
        if sink is not None and len(rows) > flushed:
            try:
                _write(sink, rows[flushed:])
            except ResultsError as exc:
                error = exc
        if progress is not None and not isinstance(error, ResultsError):
            try:
                progress(self.n_steps if error is None else k, self.n_steps)
            except KeyboardInterrupt:
                error = error or RunInterrupted(f"run stopped by the user at t={t0 + k * h:.6g} s")
        data = np.array(rows, dtype=float) if rows else np.zeros((0, len(self.columns)))
        stats = {"remote": {n: c.stats() for n, c in zip(self.names, comps) if hasattr(c, "stats")}}
        if pace is not None:
            periods = np.diff(np.array(starts)) if len(starts) > 1 else np.zeros(1)
            jitter = np.abs(periods - pace)
            stats["realtime"] = {"factor": self.realtime, "step_s": pace, "overruns": overruns,
                                 "jitter_p50_s": float(np.percentile(jitter, 50)),
                                 "jitter_p99_s": float(np.percentile(jitter, 99)),
                                 "jitter_max_s": float(jitter.max())}
        return Result(self.columns, data, error, _time.perf_counter() - wall, k, stats)

    def terminate(self):
        for c in self.comps:
            c.terminate()


FLUSH_ROWS = 100  # rows handed to the sink at a time


def _write(sink, rows):
    try:
        sink.write(rows)
    except OSError as exc:
        raise ResultsError(f"results could not be written ({exc.strerror or exc}); "
                           f"the run was stopped and earlier results were left as they were") from None


def run_or_raise(master: Master, progress=None) -> Result:
    res = master.run(progress)
    if res.error is not None:
        raise res.error
    return res
