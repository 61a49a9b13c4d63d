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

from . import fastloop, interrupt, planner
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
from .schedule import Read
from .system import System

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


def check_window(ordering, step_size, start, stop, realtime=None) -> None:
    """The run's ordering, step, time window and pacing, checked before anything is planned."""
    if ordering not in ORDERINGS:
        raise SystemDescriptionError(f"ordering: expected one of {ORDERINGS}, got {ordering!r}")
    if not (step_size > 0 and stop > start):
        raise SystemDescriptionError(f"step size/time: need step_size > 0 and stop > start, got "
                                     f"step_size={step_size}, start={start}, stop={stop}")
    if realtime is not None and not realtime > 0:
        raise SystemDescriptionError(f"realtime: expected a factor > 0, got {realtime!r}")


def rec_every(step_size, record_interval) -> int:
    """Record every how many communication points."""
    return 1 if record_interval is None else max(1, int(round(record_interval / step_size)))


class Master:
    def __init__(self, system: System, components: dict, step_size: float, start: float = 0.0, stop: float = 150.0,
                 ordering: str = "jacobi", record="all", record_interval: float | None = None,
                 realtime: float | None = None, served=()):
        check_window(ordering, step_size, start, stop, realtime)
        self.system, self.h, self.t0, self.t1, self.ordering = system, step_size, start, stop, ordering
        self.realtime = realtime  # None: as fast as possible; 1.0: each step paced to the wall clock
        self.names = list(system.components)
        missing = [n for n in self.names if n not in components]
        if missing:
            raise SystemDescriptionError(f"no component instance for {missing}")
        self.comps: list[Component] = [components[n] for n in self.names]
        self.caps = [capabilities(c) for c in self.comps]  # resolved once (protocol.py)
        self.variables = {n: components[n].variables for n in self.names}
        self.n_steps = int(round((stop - start) / step_size))
        self.rec_every = rec_every(step_size, record_interval)
        self.ended = None  # {"component", "time"} when a component ended the run
        self._fast = None  # the run's calls made in C (fastloop), where they can be
        # served elsewhere: the outputs it records cross with every step (whether this master
        # reaches it remotely, or plans for the server that hosts it: component_plan)
        self.schedule = planner.build(system, self.variables, self.caps, ordering, record, self.rec_every, served)
        self._adopt(self.schedule)
        s = self.schedule
        logger.debug("%s: %d stages, %d outputs and %d extras in the value buffer, %d fused, %d reading apart",
                     system.name, len(s.stages), s.size, s.total - s.size, sum(s.fused),
                     sum(sp is not None for sp in s.split))
        for ci in self.schedule.undefer:  # it answers with the outputs after the step too
            self.comps[ci].undefer()
        for ci, n in enumerate(self.names):  # remote components bring recorded extras with a step
            if self.schedule.extra[n] and self.caps[ci].plan_extras:
                self.comps[ci].plan_extras(list(self.schedule.extra[n]), self.rec_every)

    def _adopt(self, sched):
        """The schedule's facts the loop and the observers read."""
        self.schedule = sched
        self.inputs, self.outputs, self.extra = sched.inputs, sched.outputs, sched.extra
        self.stages, self.record, self.columns = sched.stages, list(sched.record), sched.columns
        self.column_types, self.column_units = list(sched.column_types), list(sched.column_units)
        self._row = sched.row_getter()
        self._row_extras = [(ci, list(sched.extra[sched.names[ci]]), sched.extra_offsets[ci],
                             sched.extra_offsets[ci] + len(sched.extra[sched.names[ci]])) for ci in sched.row_extras]
        # per component, its slice of the value buffer
        self._span = [(o, o + len(sched.outputs[n])) for o, n in zip(sched.offsets, sched.names)]

    def setup(self, parameters: dict | None = None):
        """Set every component up (signals deferred as in :meth:`run`: a Ctrl-C here raises
        RunInterrupted once the component being set up is done)."""
        parameters = parameters or {}
        with interrupt.guard():
            for n, comp in zip(self.names, self.comps):
                params = {**self.system.components[n].parameters, **parameters.get(n, {})}
                comp.setup(self.t0, self.t1, params, list(self.inputs[n]), list(self.outputs[n]))
                if interrupt.pending() is not None:
                    raise RunInterrupted(f"stopped by {interrupt.describe(interrupt.pending())} during setup "
                                         f"(at component '{n}')", interrupt.pending())

    def row(self, t, buf):
        """The recorded row at t: the extras read into the value buffer, then one itemgetter."""
        comps = self.comps
        for ci, names, a, b in self._row_extras:
            buf[a:b] = comps[ci].get_extra(names)
        if len(buf) != self.schedule.total:
            raise self._misread(buf)
        return [t, *self._row(buf)]

    def run(self, progress=None, sink=None, observers=()) -> Result:
        """Run from start to stop. Never raises for a failure during the run: the Result holds
        the rows up to the failure and the error (see :func:`run_or_raise`).

        ``sink``: an object with ``write(rows)`` that receives the recorded rows while the run
        goes, so they reach disk as computed; ``progress(k, n)``: called every 100 steps;
        ``observers``: more :class:`~cosim_core.observers.Observer` objects. SIGINT/SIGTERM
        stop the run at the next communication point (:mod:`.interrupt`)."""
        recorder = self.recorder = Recorder(self.rec_every, sink, self.column_types)  # observers read its rows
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
        self._pending = [None] * len(self.names)
        step = self._step_jacobi if self.ordering == "jacobi" else self._step_gauss_seidel
        total = self.schedule.total
        try:
            for o in obs:
                o.started(self)
            outs = self._initial_outputs()
            self._fast = self._fast_plan()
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
                if len(outs) != total:
                    raise self._misread(outs)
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
        finally:
            if self._fast is not None:
                self._fast.release()
                self._fast = None
        return k, None

    def _fast_plan(self):
        return fastloop.plan(self)

    def _initial_outputs(self) -> list:
        buf = self.schedule.buffer()
        for (a, b), c in zip(self._span, self.comps):
            buf[a:b] = c.get_outputs()
        return buf

    def _resolve_feedthrough(self, buf):
        """At a communication point: direct-feedthrough outputs in dependency order."""
        if self._fast is not None:
            return self._fast.resolve(buf, self.k)
        comps, sched, span = self.comps, self.schedule, self._span
        fused, last = sched.fused, self.k >= self.n_steps
        for st in sched.stage_io:
            ci = st.comp
            st.inputs.apply(comps, buf)
            if fused[ci] and not last:  # evaluated at t_k and stepped to t_k+1 now
                extra = list(sched.extra[sched.names[ci]]) if self.k % self.rec_every == 0 else None
                o, e = span[ci]
                buf[o:e], self._pending[ci] = comps[ci].eval_step(self.t0 + self.k * self.h, self.h, extra)
            elif st.read is Read.RANGE:
                o = span[ci][0]
                buf[o + st.a:o + st.b] = comps[ci].get_range(st.a, st.b)
            elif st.read is Read.ALL:
                o, e = span[ci]
                buf[o:e] = comps[ci].get_outputs()

    def _step_jacobi(self, buf, t, h):
        """Every input set from the outputs at t, then every component steps (inputs held)."""
        if self._fast is not None:
            return self._fast.step(buf, t, h, self.k)
        comps, sched, span = self.comps, self.schedule, self._span
        fused = sched.fused
        for io in sched.step_io:
            io.apply(comps, buf)
        ended = None
        for ci, c in enumerate(comps):
            if fused[ci]:  # stepped in the resolution already
                continue
            try:
                c.step(t, h)
            except TerminationRequested as exc:  # the others still reach t + h
                ended = ended or exc
        for ci, read in enumerate(sched.after_step):
            if fused[ci]:
                if self._pending[ci] is not None:  # None: deferred to its next exchange
                    o, e = span[ci]
                    buf[o:e] = self._pending[ci]
            elif read is Read.ALL:
                o, e = span[ci]
                buf[o:e] = comps[ci].get_outputs()
            elif read is Read.STATE:  # the others follow in the resolution at t + h
                o = span[ci][0]
                buf[o:o + sched.split[ci][0]] = comps[ci].get_state_outputs()
        if ended is not None:
            raise ended

    def _misread(self, buf):
        """A component answered with more or fewer values than it has outputs (the value
        buffer's length changed): the run stops rather than record shifted values."""
        extra = len(buf) - self.schedule.total
        return ComponentError("?", self.t0 + self.k * self.h, f"a component answered with {extra:+d} output values: "
                              "its outputs do not match the ones it was set up with")

    def _step_gauss_seidel(self, buf, t, h):
        """Components one after the other in signal-flow order, each reading its predecessors'."""
        comps, sched, span = self.comps, self.schedule, self._span
        ended = None
        for ci in sched.gs_order:
            sched.all_inputs[ci].apply(comps, buf)
            try:
                comps[ci].step(t, h)
            except TerminationRequested as exc:
                ended = ended or exc
            o, e = span[ci]
            buf[o:e] = comps[ci].get_outputs()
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

    def terminate(self, keep: bool = False):
        """Terminate every component; with ``keep`` local FMUs keep their instances for the
        next :meth:`setup` (fmi2Reset: see :class:`~.component.LocalFMU`)."""
        if keep:
            for c in self.comps:
                c.terminate(keep=True)
            return
        terminate_all(self.comps)


def run_or_raise(master: Master, progress=None) -> Result:
    res = master.run(progress)
    if res.error is not None:
        raise res.error
    return res
