"""A system run as partitions in several processes, with the results of the single-process
Jacobi run, bit for bit.

Each worker process runs the whole schedule of :class:`~.master.Master` (the same stages, in
the same order) but instantiates only its own components; every other component is a
:class:`_Proxy` whose outputs the owner publishes in shared memory. Workers meet at barriers:
once after the step (the state-only outputs of the new communication point are published) and
once after each *wave* of the feedthrough resolution, a wave being the stages that need no
value another worker computes later in the same resolution (:func:`waves`). Every value a
worker reads from another one was published before a barrier both passed, so reads never
race with writes; values of communication point k live in buffer k mod 2 (a worker is at most
one barrier ahead of another). A stage's outputs depend only on the final values of the inputs
they depend on, which the waves order exactly as the single process does: the results are
identical, and tests check it.

The parent process only plans, merges the rows the workers record (each records its own
components' columns and streams them in blocks) and hands them to the sink as they complete.
A worker that fails or is interrupted breaks the barrier; the others stop at their next one;
the rows all workers computed are kept and the first error is the run's error. SIGINT and
SIGTERM go to the parent, which asks the workers to stop at their next communication point.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
import time as _time
import traceback

import numpy as np

from . import fastloop, interrupt, planner
from .component import LocalFMU, describe_fmu
from .errors import ComponentError, FormationError, RunInterrupted, SystemDescriptionError, TerminationRequested
from .master import Master, Result, check_window, rec_every
from .observers import Observer
from .protocol import capabilities, terminate_all
from .schedule import Read, Schedule
from .shm import Shared, SpinBarrier


class _Broken(FormationError):
    """Another worker stopped: this one stops at the barrier."""


def waves(sched: Schedule, part_of: list, stage_indices: bool = False) -> list:
    """The resolution stages of a schedule (component indices, global order) grouped into
    waves. A stage depends on the latest earlier stage of its own component and of every
    component that drives it; a dependency on another partition's stage puts it at least one
    wave later. Each stage goes into the latest wave its dependents allow (as late as
    possible): what no other partition waits for is resolved while the others resolve too.
    Each wave lists its stages' components, or with ``stage_indices`` the stages' indices."""
    drives = {}
    for ci, routes in enumerate(sched.routes):
        drives.setdefault(ci, set()).update(r.src for r in routes)
    stages = sched.stages
    latest, deps = {}, []
    for j, cj in enumerate(stages):
        d = []
        for src in {cj} | drives.get(cj, set()):
            if src in latest:
                i = latest[src]
                d.append((i, 1 if part_of[src] != part_of[cj] else 0))
        deps.append(d)
        latest[cj] = j
    earliest = []
    for j in range(len(stages)):
        earliest.append(max((earliest[i] + c for i, c in deps[j]), default=0))
    last = max(earliest, default=0)
    wave_of = [last] * len(stages)
    for j in range(len(stages) - 1, -1, -1):
        for i, c in deps[j]:
            wave_of[i] = min(wave_of[i], wave_of[j] - c)
    out = [[] for _ in range(last + 1)] if stages else []
    for j, w in enumerate(wave_of):
        out[w].append(j)
    return out if stage_indices else [[stages[j] for j in wave] for wave in out]


class _Proxy:
    """A component of another worker: its outputs come from shared memory."""

    typed = True
    split_reads = True  # as the local FMU it stands for: every worker plans the same reads
    lazy_outputs = True

    def __init__(self, name, source):
        self.name = name
        self.variables = describe_fmu(source)[1]

    def setup(self, *args):
        pass

    def set_inputs(self, values, which=None):
        pass

    def step(self, t, h):
        pass

    def get_state_outputs(self, *args):  # the reads it plans are served from shared memory (_fetch)
        raise RuntimeError(f"{self.name}: a component of another worker is read from shared memory")

    get_range = get_outputs = get_state_outputs

    def terminate(self):
        pass


class _PartMaster(Master):
    """The schedule of one worker: local components run, the others are read."""

    def __init__(self, system, comps, local, part_of, array, barrier, stop_flag, **kw):
        super().__init__(system, comps, **kw)
        if self.ordering != "jacobi":
            raise SystemDescriptionError("processes > 1: only the jacobi ordering runs in partitions")
        self.local = [ci for ci, n in enumerate(self.names) if n in local]
        self.foreign = [ci for ci, n in enumerate(self.names) if n not in local]
        self.is_local = [n in local for n in self.names]
        self.shared = Shared(self.schedule.size, array)
        self.barrier, self.stop_flag = barrier, stop_flag
        self._waves = waves(self.schedule, part_of, stage_indices=True)
        self._adopt(self.schedule.keep(local))  # it records its own components' columns

    def setup(self, parameters=None):
        for ci in self.local:
            n = self.names[ci]
            self.comps[ci].setup(self.t0, self.t1, dict(self.system.components[n].parameters), list(self.inputs[n]),
                                 list(self.outputs[n]))

    def sync(self):
        try:
            self.barrier.wait()
        except threading.BrokenBarrierError:
            raise _Broken("another worker stopped") from None

    def _publish(self, r, ci, buf, read, a=0, b=0):
        """A local component's read of the plan (as the single process makes it), published."""
        comp = self.comps[ci]
        if read is Read.NONE:
            return
        values = comp.get_range(a, b) if read is Read.RANGE else comp.get_state_outputs() if read is Read.STATE \
            else comp.get_outputs()
        lo, hi = self.schedule.span_of(ci, read, a, b)
        buf[lo:hi] = values
        self.shared.put(r, lo, values)

    def _fetch(self, r, ci, buf, read, a=0, b=0):
        """The same values of another worker's component, from the shared buffer."""
        if read is not Read.NONE:
            lo, hi = self.schedule.span_of(ci, read, a, b)
            buf[lo:hi] = self.shared.get(r, lo, hi)

    def _initial_outputs(self):
        buf = self.schedule.buffer()
        for ci in self.local:
            self._publish(0, ci, buf, Read.ALL)
        self.sync()
        for ci in self.foreign:
            self._fetch(0, ci, buf, Read.ALL)
        return buf

    def _fast_plan(self):
        return fastloop.plan_partition(self, self._waves)

    def _terminated(self, exc, k, outs, obs):
        # the other workers do not know of the request: their next rows would be of another
        # time; the run stops with one error (its rows up to t_k kept) rather than mix them
        raise SystemDescriptionError(f"{exc}: a component that ends the run is not supported in partitions "
                                     f"(run with processes = 1)") from None

    def _resolve_feedthrough(self, buf):
        if self._fast is not None:
            return self._fast.resolve(buf, self.k, self.sync)
        r, io, comps = self.k, self.schedule.stage_io, self.comps
        for wave in self._waves:
            for j in wave:
                st = io[j]
                if self.is_local[st.comp]:
                    st.inputs.apply(comps, buf)
                    self._publish(r, st.comp, buf, st.read, st.a, st.b)
            self.sync()
            for j in wave:
                st = io[j]
                if not self.is_local[st.comp]:
                    self._fetch(r, st.comp, buf, st.read, st.a, st.b)

    def _step_jacobi(self, buf, t, h):
        if self._fast is not None:
            return self._fast.step(buf, t, h, self.k, self.sync)
        comps, r = self.comps, self.k + 1
        for io in self.schedule.step_io:
            if self.is_local[io.comp]:
                io.apply(comps, buf)
        ended = None
        for ci in self.local:
            try:
                comps[ci].step(t, h)
            except TerminationRequested as exc:  # the others still reach t + h (as Master does)
                ended = ended or exc
        after = self.schedule.after_step
        for ci in self.local:
            self._publish(r, ci, buf, after[ci])
        self.sync()
        for ci in self.foreign:
            self._fetch(r, ci, buf, after[ci])
        if ended is not None:
            raise ended


class _StopFlag(Observer):
    """The parent's stop request, seen at every communication point; a parent that died (its
    children are handed to another process) stops the worker too."""

    def __init__(self, flag):
        self.flag, self.parent = flag, os.getppid()

    def communication_point(self, k, t, outs):
        if self.flag.value:
            raise RunInterrupted(f"run stopped by {interrupt.describe(self.flag.value)} at t={t:.6g} s",
                                 self.flag.value)
        if k % 100 == 0 and os.getppid() != self.parent:
            raise RunInterrupted("the parent process is gone", signal.SIGTERM)


class _PipeSink:
    """Row blocks to the parent as arrays: pickled and merged without a Python object per value
    (the parent shares the cores with the workers; its time is theirs)."""

    def __init__(self, conn, text):
        self.conn, self.dtype = conn, object if text else float

    def write(self, rows):
        self.conn.send(("rows", np.array(rows, dtype=self.dtype)))


def _worker(conn, index, system, local, part_of, array, barrier, stop_flag, kw):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides; it asks through stop_flag
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    barrier.me = index
    comps, master = {}, None
    try:
        for n, spec in system.components.items():
            comps[n] = LocalFMU(n, spec.source) if n in local else _Proxy(n, spec.source)
        master = _PartMaster(system, comps, local, part_of, array, barrier, stop_flag, **kw)
        master.setup()
        conn.send(("ready", master.columns))
        text = any(ty == "String" for ty in master.column_types)
        res = master.run(sink=_PipeSink(conn, text), observers=[_StopFlag(stop_flag)])
        error = res.error
    except BaseException as exc:  # setup failed: the others must not wait for this worker
        error = exc if isinstance(exc, FormationError) else ComponentError("?", 0.0, f"{type(exc).__name__}: {exc}")
        res = None
        conn.send(("trace", traceback.format_exc()))
    if error is not None:
        barrier.abort()
    terminate_all(comps.values())
    broken = isinstance(error, _Broken)
    reason = None if error is None or broken else (type(error).__name__, str(error), getattr(error, "signum", 2))
    conn.send(("done", reason, res.steps if res is not None else 0))
    conn.close()


class WorkerError(ComponentError):
    """A component of a worker process failed (the message names it and the time)."""

    def __init__(self, message):
        RuntimeError.__init__(self, message)
        self.component, self.time, self.detail = "?", float("nan"), message


def _rebuild(kind, message, signum=2):
    if kind == "RunInterrupted":
        return RunInterrupted(message, signum)
    if kind in ("SystemDescriptionError", "AlgebraicLoopError"):
        return SystemDescriptionError(message)
    return WorkerError(message)


class PartitionedMaster:
    """Runs ``system`` as ``groups`` (lists of component names, one per worker process) with
    the interface of :class:`~.master.Master` (``columns``, ``setup``, ``run``, ``terminate``)."""

    def __init__(self, system, groups, step_size, start=0.0, stop=150.0, ordering="jacobi", record="all",
                 record_interval=None, realtime=None):
        if realtime:
            raise SystemDescriptionError("processes > 1: real-time pacing needs one process")
        if ordering != "jacobi":
            raise SystemDescriptionError("processes > 1: only the jacobi ordering runs in partitions")
        named = [n for g in groups for n in g]
        if sorted(named) != sorted(system.components) or len(set(named)) != len(named):
            raise SystemDescriptionError("partitions: every component in exactly one partition")
        for n, spec in system.components.items():
            if spec.remote:
                raise SystemDescriptionError(f"processes > 1: component '{n}' is served remotely; partitions run "
                                             f"local FMUs only")
        proxies = [_Proxy(n, s.source) for n, s in system.components.items()]
        self.kw = dict(step_size=step_size, start=start, stop=stop, ordering=ordering, record=record,
                       record_interval=record_interval)
        check_window(ordering, step_size, start, stop)  # the checks and the schedule, before any process starts
        plan = planner.build(system, {p.name: p.variables for p in proxies}, [capabilities(p) for p in proxies],
                              ordering, record, rec_every(step_size, record_interval))
        self.system, self.groups, self.columns = system, [list(g) for g in groups], plan.columns
        self.column_types, self.column_units = list(plan.column_types), list(plan.column_units)
        self.n_steps = int(round((stop - start) / step_size))
        self.part_of = [next(i for i, g in enumerate(self.groups) if n in g) for n in plan.names]
        self.size = plan.size
        self.procs = []

    def setup(self, parameters=None):
        if parameters:
            raise SystemDescriptionError("processes > 1: parameters are set in the system")
        ctx = mp.get_context("spawn")
        self.array = ctx.RawArray("d", 2 * max(self.size, 1))
        self.barrier = SpinBarrier(ctx, len(self.groups))
        self.stop_flag = ctx.RawValue("i", 0)
        self.conns = []
        for i, g in enumerate(self.groups):
            a, b = ctx.Pipe(duplex=False)
            p = ctx.Process(target=_worker, args=(b, i, self.system, set(g), self.part_of, self.array, self.barrier,
                                                  self.stop_flag, self.kw), daemon=True)
            p.start()
            b.close()
            self.procs.append(p)
            self.conns.append(a)
        self.local_columns = []
        for i, _conn in enumerate(self.conns):
            msg = self._recv(i)
            if msg[0] != "ready":
                self.terminate()
                kind, text, _ = msg[1] if msg[0] == "done" and msg[1] else ("FormationError", "worker failed", 2)
                raise _rebuild(kind, f"partition {i + 1}: {text}")
            self.local_columns.append(msg[1])
        self.index = [[self.columns.index(c) for c in cols] for cols in self.local_columns]

    def _recv(self, i):
        while True:
            msg = self.conns[i].recv()
            if msg[0] != "trace":
                return msg

    def run(self, progress=None, sink=None, observers=()) -> Result:
        wall = _time.perf_counter()
        blocks = [[] for _ in self.conns]  # row blocks received per worker, not yet merged
        have = [0] * len(self.conns)
        merged, done, error, steps, stats = [], [False] * len(self.conns), None, 0, {"processes": len(self.conns)}
        with interrupt.guard():
            while not all(done):
                if interrupt.pending() is not None and not self.stop_flag.value:
                    self.stop_flag.value = interrupt.pending()
                ready = mp.connection.wait([c for c, d in zip(self.conns, done) if not d], timeout=0.2)
                for conn in ready:
                    i = self.conns.index(conn)
                    try:
                        msg = conn.recv()
                    except EOFError:
                        done[i] = True
                        self.barrier.abort()
                        error = error or ComponentError("?", 0.0, f"partition {i + 1}: the worker process died")
                        continue
                    if msg[0] == "rows":
                        blocks[i].append(msg[1])
                        have[i] += len(msg[1])
                    elif msg[0] == "done":
                        done[i] = True
                        if msg[1] is not None and error is None:
                            error = _rebuild(*msg[1])
                        steps = max(steps, msg[2])
                n = min(have)
                if n:
                    rows = self._merge(blocks, have, n)
                    merged.append(rows)
                    if sink is not None:
                        sink.write(rows.tolist())
                    if progress is not None:
                        progress(int(round((rows[-1, 0] - self.kw["start"]) / self.kw["step_size"])), self.n_steps)
        for p in self.procs:
            p.join(timeout=10)
        text = any(ty == "String" for ty in self.column_types)  # object rows, as Recorder.data gives them
        data = np.concatenate(merged).astype(object if text else float) if merged else \
            np.zeros((0, len(self.columns)), dtype=object if text else float)
        return Result(self.columns, data, error, _time.perf_counter() - wall, steps, stats, self.column_types,
                      self.column_units)

    def _merge(self, blocks, have, n):
        """The first ``n`` rows every worker sent, each worker's columns at their places."""
        text = any(ty == "String" for ty in self.column_types)
        rows = np.zeros((n, len(self.columns)), dtype=object if text else float)
        for i, b in enumerate(blocks):
            part = np.concatenate(b) if len(b) > 1 else b[0]
            rows[:, self.index[i]] = part[:n]
            b[:] = [part[n:]] if len(part) > n else []
            have[i] -= n
        return rows

    def terminate(self):
        for p in self.procs:
            if p.is_alive():
                p.join(timeout=5)
            if p.is_alive():
                p.kill()
        self.procs = []


__all__ = ["PartitionedMaster", "waves"]
