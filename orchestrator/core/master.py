"""Fixed-step co-simulation master over the component protocol.

Orderings:
- ``jacobi`` (default): at each communication point t_k every component's outputs are read,
  direct-feedthrough outputs are then resolved in dependency order (set inputs, read outputs),
  every input is set and all components step from t_k to t_k + h. Every component sees its
  inputs at t_k: the sample-and-hold semantics of :mod:`formation_law.direct`.
- ``gauss-seidel``: components step one after the other in signal-flow order
  (:func:`~.system.signal_flow_order`: a component after those that drive it; a loop opened
  at a state); each reads the outputs its predecessors produced in the same macro step.

Every FMI 2.0 variable type moves through its own fmi2Get/fmi2Set call. A component that asks
to end the simulation (fmi2Discard with fmi2Terminated) ends the run there: status ok, its
last sample recorded at its last successful time.

Value references are resolved once at setup; the loop moves plain lists of floats.
"""

from __future__ import annotations

import logging
import time as _time
from dataclasses import dataclass, field

import numpy as np

from . import interrupt, stepplan
from .component import Component, SupportsStats
from .errors import (
    ComponentError,
    FormationError,
    ResultsError,
    RunInterrupted,
    SystemDescriptionError,
    TerminationRequested,
)
from .observers import Progress, RealTimePacer, Recorder, StopOnSignal
from .protocol import capabilities, terminate_all
from .system import System, check, evaluation_plan, signal_flow_order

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
    types: list = field(default_factory=list)  # FMI type per column ("Real" for time)
    units: list = field(default_factory=list)  # unit per column ("" when the FMU gives none)

    def column(self, name: str) -> np.ndarray:
        try:
            return self.data[:, self.columns.index(name)]
        except ValueError:
            raise KeyError(f"no recorded column {name!r}") from None

    @property
    def time(self) -> np.ndarray:
        return self.data[:, 0]


class Master:
    def __init__(self, system: System, components: dict, step_size: float, start: float = 0.0, stop: float = 150.0,
                 ordering: str = "jacobi", record="all", record_interval: float | None = None,
                 realtime: float | None = None, served=()):
        if ordering not in ORDERINGS:
            raise SystemDescriptionError(f"ordering: expected one of {ORDERINGS}, got {ordering!r}")
        if not (step_size > 0 and stop > start):
            raise SystemDescriptionError(f"step size/time: need step_size > 0 and stop > start, got "
                                         f"step_size={step_size}, start={start}, stop={stop}")
        self.system, self.h, self.t0, self.t1, self.ordering = system, step_size, start, stop, ordering
        if realtime is not None and not realtime > 0:
            raise SystemDescriptionError(f"realtime: expected a factor > 0, got {realtime!r}")
        self.realtime = realtime  # None: as fast as possible; 1.0: each step paced to the wall clock
        self.names = list(system.components)
        missing = [n for n in self.names if n not in components]
        if missing:
            raise SystemDescriptionError(f"no component instance for {missing}")
        self.comps: list[Component] = [components[n] for n in self.names]
        self.caps = [capabilities(c) for c in self.comps]  # resolved once (protocol.py)
        self.variables = {n: components[n].variables for n in self.names}
        check(system, self.variables)
        self.n_steps = int(round((stop - start) / step_size))
        rec_every = 1 if record_interval is None else max(1, int(round(record_interval / step_size)))
        self.rec_every = rec_every
        # served elsewhere: the outputs it records cross with every step (whether this master
        # reaches it remotely, or plans for the server that hosts it: component_plan)
        self.served = {n for n in self.names if system.components[n].remote} | set(served)
        self.ended = None  # {"component", "time"} when a component ended the run
        self._plan(record)

    def _plan(self, record):
        idx = {n: i for i, n in enumerate(self.names)}
        inputs = {n: [] for n in self.names}
        outputs = {n: [] for n in self.names}
        for c in self.system.connections:
            inputs[c.dst[0]].append(c.dst[1])
            if c.src[1] not in outputs[c.src[0]]:
                outputs[c.src[0]].append(c.src[1])
            for end, (comp, var) in (("from", c.src), ("to", c.dst)):
                vtype = self.variables[comp][var].type
                if vtype != "Real" and not self.caps[idx[comp]].typed:
                    raise SystemDescriptionError(
                        f'connection "{c.src[0]}"."{c.src[1]}" -> "{c.dst[0]}"."{c.dst[1]}": {vtype} signal {end} '
                        f"'{comp}', which is served remotely: only Real signals cross a transport")
        record, extra = self._plan_record(record, outputs)
        self._order_and_route(inputs, outputs, extra, record, idx)

    def _plan_record(self, record, outputs):
        """The recorded (component, output) list and, per component, the outputs read at
        recording instants only (``extra``); the others join ``outputs``."""
        extra = {n: [] for n in self.names}
        connected = {c.src for c in self.system.connections}
        if record == "all":
            record = [(n, v) for n in self.names for v, info in self.variables[n].items() if info.causality == "output"]
        for comp, var in record:
            info = self.variables.get(comp, {}).get(var)
            if info is None or info.causality != "output":
                raise SystemDescriptionError(f"record: no output '{var}' in component '{comp}'")
            if var in outputs[comp] or var in extra[comp]:
                continue
            # an output no input reads is read at recording instants only by a component that
            # offers it (``lazy_outputs``: a local model then computes it only there); a served
            # component sends its recorded Real outputs with every step
            lazy = self.caps[self.names.index(comp)].lazy_outputs and comp not in self.served
            if info.type != "Real" or ((comp, var) not in connected and lazy):
                extra[comp].append(var)
            else:
                outputs[comp].append(var)
        return record, extra

    def _order_and_route(self, inputs, outputs, extra, record, idx):
        # state-only outputs first (read apart from the others, see _split), then the others
        # by the stage that computes them (each stage reads one range); within each, and for
        # the inputs, value-reference order: a call's references are consecutive runs
        stage_names, self._node_stage = evaluation_plan(self.system, self.variables, self.names)
        for n in self.names:
            var = self.variables[n]
            outputs[n].sort(key=lambda v, n=n, var=var: (var[v].depends != (), self._node_stage.get((n, v), -1),
                                                         var[v].vr))
            inputs[n].sort(key=lambda v, var=var: var[v].vr)
        self.inputs, self.outputs, self.extra = inputs, outputs, extra
        self.record = [(n, v) for n, v in record]
        # routes: per component, (source component index, source output position) per input;
        # transforms: per component, (input position, function) for the connections that have one
        self.routes, self.transforms = [], []
        for n in self.names:
            r, x = [], []
            for j, inp in enumerate(inputs[n]):
                c = next(c for c in self.system.connections if c.dst == (n, inp))
                r.append((idx[c.src[0]], outputs[c.src[0]].index(c.src[1])))
                if c.transform is not None:
                    x.append((j, c.transform))
            self.routes.append(r)
            self.transforms.append(x)
        self._compile_gather()
        self.stages = [idx[n] for n in stage_names]
        self.gs_order = [idx[n] for n in signal_flow_order(self.system, self.variables, self.names)] \
            if self.ordering == "gauss-seidel" else list(range(len(self.names)))
        self._plan_reads(outputs)
        self._rec_map = []  # (component index, kind, position)
        self._row_fn = self._row_plan = None
        for comp, var in self.record:
            ci = idx[comp]
            if var in self.extra[comp]:
                self._rec_map.append((ci, 1, self.extra[comp].index(var)))
            else:
                self._rec_map.append((ci, 0, self.outputs[comp].index(var)))
        self.columns = ["time"] + [f"{c}.{v}" for c, v in self.record]
        self.column_types = ["Real"] + [self.variables[c][v].type for c, v in self.record]
        self.column_units = ["s"] + [self.variables[c][v].unit for c, v in self.record]

    def _plan_reads(self, outputs):
        stepplan.plan_reads(self, outputs)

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

    def row(self, t, outs):
        """The recorded row at t: a list display over constant indices, compiled once per
        recording plan (the partitioned master keeps a subset of it)."""
        if self._row_fn is None or self._row_plan is not self._rec_map:
            self._compile_row()
        comps, extra, names = self.comps, self.extra, self.names
        ex = {ci: comps[ci].get_extra(extra[names[ci]]) for ci in self._row_extras}
        return self._row_fn(t, outs, ex)

    def _compile_row(self):
        items = [f"ex[{ci}][{p}]" if kind else f"outs[{ci}][{p}]" for ci, kind, p in self._rec_map]
        self._row_fn = eval(f"lambda t, outs, ex: [t, {', '.join(items)}]", {}, {})  # noqa: S307 (ints only)
        self._row_extras = sorted({ci for ci, kind, _ in self._rec_map if kind})
        self._row_plan = self._rec_map

    def run(self, progress=None, sink=None, observers=()) -> Result:
        """Run from start to stop. Never raises for a failure during the run: the Result holds
        the rows up to the failure and the error (see :func:`run_or_raise`).

        ``sink``: an object with ``write(rows)`` that receives the recorded rows while the run
        goes, so they reach disk as computed; ``progress(k, n)``: called every 100 steps;
        ``observers``: more :class:`~orchestrator.core.observers.Observer` objects. SIGINT/SIGTERM
        stop the run at the next communication point (:mod:`.interrupt`)."""
        recorder = Recorder(self.rec_every, sink, self.column_types)
        obs = [StopOnSignal(), recorder]
        if self.realtime:
            obs.append(RealTimePacer(self.h, self.realtime))
        if progress is not None:
            obs.append(Progress(progress, self.n_steps))
        obs.extend(observers)
        wall = _time.perf_counter()
        with interrupt.guard():
            k, error = self._loop(obs)
            stats, error = self._finish(obs, error)
        data = recorder.data(len(self.columns))
        return Result(self.columns, data, error, _time.perf_counter() - wall, k, stats, self.column_types,
                      self.column_units)

    def _loop(self, obs) -> tuple[int, Exception | None]:
        """The co-simulation algorithm; (last communication point, error or None)."""
        h, t0, k = self.h, self.t0, 0
        self.k, self.ended = 0, None
        step = self._step_jacobi if self.ordering == "jacobi" else self._step_gauss_seidel
        try:
            for o in obs:
                o.started(self)
            outs = self._initial_outputs()
            for k in range(self.n_steps + 1):
                t = t0 + k * h
                self.k = k  # the communication point reached (observers read it)
                if k == 0 or self.ordering == "jacobi":
                    self._resolve_feedthrough(outs)
                for o in obs:
                    o.communication_point(k, t, outs)
                if k == self.n_steps:
                    break
                try:
                    step(outs, t, h)
                except TerminationRequested as exc:
                    self._terminated(exc, k, outs, obs)
                    return k + 1, None
                for o in obs:
                    o.stepped(k, t)
        except RunInterrupted as exc:
            return k, exc
        except KeyboardInterrupt:  # raised inside a component (guarded runs defer signals instead)
            return k, RunInterrupted(f"run stopped by the user at t={t0 + k * h:.6g} s")
        except FormationError as exc:
            return k, exc
        except Exception as exc:  # a component implementation's own bug: still keep the results
            return k, ComponentError("?", t0 + k * h, f"{type(exc).__name__}: {exc}")
        return k, None

    def _initial_outputs(self) -> list:
        return [c.get_outputs() for c in self.comps]

    def _compile_gather(self):
        """Per component, a function outs -> its input values: a list display over constant
        indices (with the transformations around their values), compiled once: no loop and no
        unpacking per value in the hot path."""
        self._gather = [self._gather_fn(ci) for ci in range(len(self.routes))]

    def _gather_fn(self, ci, positions=None):
        """outs -> the values of component ci's inputs at ``positions`` (default: all)."""
        route = self.routes[ci]
        positions = range(len(route)) if positions is None else positions
        fns = dict(self.transforms[ci])
        items = [f"x{j}(outs[{route[j][0]}][{route[j][1]}])" if j in fns else f"outs[{route[j][0]}][{route[j][1]}]"
                 for j in positions]
        used = {j: fns[j] for j in positions if j in fns}
        args = "".join(f", x{j}=x{j}" for j in used)
        code = f"lambda outs{args}: [{', '.join(items)}]"
        return eval(code, {}, {f"x{j}": fn for j, fn in used.items()})  # noqa: S307 (ints only)

    def _resolve_feedthrough(self, outs):
        """At a communication point: direct-feedthrough outputs in dependency order."""
        comps, fused = self.comps, self._fused
        last = self.k >= self.n_steps
        for ci, read, a, b, sel, gather in self._stage_io:
            if sel is None:
                comps[ci].set_inputs(gather(outs))
            elif sel:
                comps[ci].set_inputs(gather(outs), sel)
            if fused[ci] and not last:  # evaluated at t_k and stepped to t_k+1 now
                extra = self.extra[self.names[ci]] if self.k % self.rec_every == 0 else None
                outs[ci], self._pending[ci] = comps[ci].eval_step(self.t0 + self.k * self.h, self.h, extra)
                continue
            if read == "range":
                outs[ci][a:b] = comps[ci].get_range(a, b)
            elif read == "all":
                outs[ci] = comps[ci].get_outputs()

    def _step_jacobi(self, outs, t, h):
        """Every input set from the outputs at t, then every component steps (inputs held)."""
        comps, fused = self.comps, self._fused
        for ci, sel, gather in self._step_io:
            if sel is None:
                comps[ci].set_inputs(gather(outs))
            else:
                comps[ci].set_inputs(gather(outs), sel)
        ended = None
        for ci, c in enumerate(comps):
            if fused[ci]:  # stepped in the resolution already
                continue
            try:
                c.step(t, h)
            except TerminationRequested as exc:  # the others still reach t + h
                ended = ended or exc
        for ci, read in enumerate(self._after_step):
            if fused[ci]:
                if self._pending[ci] is not None:  # None: deferred to its next exchange
                    outs[ci] = self._pending[ci]
            elif read == "all":
                outs[ci] = comps[ci].get_outputs()
            elif read is not None:  # the others follow in the resolution at t + h
                outs[ci][:self._split[ci][0]] = comps[ci].get_state_outputs()
        if ended is not None:
            raise ended

    def _step_gauss_seidel(self, outs, t, h):
        """Components one after the other in signal-flow order, each reading its predecessors'."""
        comps, gather = self.comps, self._gather
        ended = None
        for ci in self.gs_order:
            comps[ci].set_inputs(gather[ci](outs))
            try:
                comps[ci].step(t, h)
            except TerminationRequested as exc:
                ended = ended or exc
            outs[ci] = comps[ci].get_outputs()
        if ended is not None:
            raise ended

    def _terminated(self, exc, k, outs, obs):
        """A component asked to end the run in the step from t_k: the last sample (at its last
        successful time, on the recording grid or not) is recorded, the run ends ok."""
        self.k = k + 1
        self.ended = {"component": exc.component, "time": exc.time}
        if self.ordering == "jacobi":
            self._resolve_feedthrough(outs)
        for o in obs:
            if isinstance(o, Recorder):
                o.sample(exc.time, outs)
            o.stepped(k, self.t0 + k * self.h)
        logger.info("%s", exc)

    def _finish(self, obs, error):
        stats = {"remote": {n: c.stats() for n, c in zip(self.names, self.comps) if isinstance(c, SupportsStats)}}
        if self.ended is not None:
            stats["ended_by"] = self.ended
        for o in obs:
            try:
                stats.update(o.finished(error) or {})
            except ResultsError as exc:  # the rows could not be written: that is the outcome
                error = exc
            except KeyboardInterrupt:
                error = error or RunInterrupted("run stopped by the user")
        return stats, error

    def terminate(self):
        terminate_all(self.comps)


def run_or_raise(master: Master, progress=None) -> Result:
    res = master.run(progress)
    if res.error is not None:
        raise res.error
    return res
