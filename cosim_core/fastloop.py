"""The master's per-step FMI calls made in C: the same calls, values and order as the Python
loop of :class:`~.master.Master` and the partitioned workers, without a Python frame per call.

At each communication point the Jacobi master sets inputs gathered from the value buffer,
reads outputs into it and steps, on every local FMU: about four FMI calls per FMU and step,
each through a ctypes call and a few Python frames of the master. Here the schedule
(:mod:`.schedule`) becomes, once per run, a list of operations over the FMUs' own
``fmi2SetReal`` / ``fmi2GetReal`` / ``fmi2DoStep`` that ``fastloop.c`` executes; the value
buffer stays the Python list the recorder and the observers read. A call that answers with a
status other than fmi2OK, or logs an error, hands back to Python, which decides as
:class:`~.component.LocalFMU` does, and goes on.

It runs where every component is a local FMU with Real inputs and outputs (this project's
FMUs and most others), the connections carry no transformation and the ordering is Jacobi;
any other run, or ``FORMATION_FAST_LOOP=0``, or a machine without a C compiler and Python's
headers, keeps the Python loop. Both give identical results (tests compare them)."""

from __future__ import annotations

import ctypes
import functools
import logging
import os
import tempfile
from pathlib import Path
from typing import NamedTuple

from . import cbuild
from .errors import TerminationRequested
from .schedule import Read

logger = logging.getLogger(__name__)

ENV = "FORMATION_FAST_LOOP"  # "0": the Python loop
SOURCE = Path(__file__).with_name("fastloop.c")
SET, GET, DO, FETCH = 0, 1, 2, 3  # fastloop.c's operation kinds
_FLAGS = ["-O2", "-fPIC", "-shared", "-fno-ident", "-s", "-Wl,--build-id=none"]


class FastIO(NamedTuple):
    """What the C loop calls on a local FMU: its functions' addresses, instance, value references."""

    set: int
    get: int
    do: int
    comp: int
    in_vrs: list
    out_vrs: list
    release: int  # the GIL released around its calls (an FMU not run by this interpreter)
    logged: int  # the address of its flag: an error logged, not yet looked at (FMULog)
    fmi3: int = 0  # FMI 3.0's calls (fmi3SetFloat64, fmi3GetFloat64, fmi3DoStep)
    flags: int = 0  # FMI 3.0: the address of doStep's three flags (c_bool)
    last: int = 0  # FMI 3.0: the address of doStep's lastSuccessfulTime (c_double)


class _Memory(ctypes.Structure):
    _fields_ = [("val", ctypes.c_void_p), ("seen", ctypes.c_longlong)]


class _Op(ctypes.Structure):
    _fields_ = [(n, ctypes.c_int) for n in ("kind", "release", "n", "lo", "publish")] + \
        [(n, ctypes.c_void_p) for n in ("logged", "mine", "other", "mem", "fn", "comp", "vr", "pos", "val")] + \
        [("fmi3", ctypes.c_int), ("flags", ctypes.c_void_p), ("last", ctypes.c_void_p)]


@functools.lru_cache(maxsize=1)
def library():
    """``fl_run`` of fastloop.c compiled here (cached per machine), or None where it cannot be."""
    if os.environ.get(ENV, "1") == "0":
        return None
    cc, inc = cbuild.compiler(cpp=False), cbuild.python_headers()
    if not cc or not inc:
        logger.info("no C compiler or Python headers: the master's loop runs in Python")
        return None
    flags = [*_FLAGS, "-I", inc, "-o", "fastloop.so", "fastloop.c"]
    try:
        files = {"fastloop.c": SOURCE.read_text()}
        path = cbuild.cache_dir("fastloop") / f"fastloop-{cbuild.key(cc, inc, files, flags)}.so"
        if not path.is_file():
            data = cbuild.compile_files(cc, files, flags, "fastloop.so", "the master's C loop (cosim_core/fastloop.c)")
            if not cbuild.store(path, data):  # a read-only cache: a file of this process's own
                path = Path(tempfile.mkdtemp(prefix="formation_fastloop_")) / "fastloop.so"
                path.write_bytes(data)
        lib = ctypes.PyDLL(str(path))
    except (cbuild.CompileError, OSError) as exc:
        logger.info("the master's loop runs in Python: %s", exc)
        return None
    fn = lib.fl_run
    fn.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int, ctypes.py_object, ctypes.c_ssize_t, ctypes.c_void_p,
                   ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_void_p]
    fn.restype = ctypes.c_int
    return fn


class Plan:
    """A run's operations and its segments (runs of operations between two barriers)."""

    def __init__(self, master, local):
        self.master, self.comps, self.local = master, master.comps, local
        self.io = {ci: master.comps[ci].fast_io() for ci in local}
        self.sched = master.schedule
        self._ops, self._meta, self._keep = [], [], []
        self._memories, self._counters = {}, {}
        self.resolve_segments, self.step_segments = [], []
        self._status = ctypes.c_int(0)
        self._fn = library()
        self.shared, self.width = 0, 0

    # -- building ------------------------------------------------------------------------------
    def _array(self, ctype, values):
        arr = (ctype * max(1, len(values)))(*values)
        self._keep.append(arr)
        return arr

    def _counter(self, ci):
        if ci not in self._counters:
            self._counters[ci] = self._array(ctypes.c_longlong, [0, 0])  # full sets, subset sets
        return self._counters[ci]

    def _memory(self, ci, which, n):
        m = self._memories.get((ci, which))
        if m is None:
            val = self._array(ctypes.c_double, [0.0] * n)
            m = self._memories[(ci, which)] = _Memory(ctypes.addressof(val), -1)
        return m

    def _add(self, kind, ci, what, **kw):
        io = self.io.get(ci)
        op = _Op(kind=kind, n=kw.get("n", 0), lo=kw.get("lo", 0), publish=kw.get("publish", 0))
        if io is not None:
            op.release, op.comp, op.logged = io.release, io.comp, io.logged
            op.fmi3, op.flags, op.last = io.fmi3, io.flags, io.last
            op.fn = {SET: io.set, GET: io.get, DO: io.do}.get(kind, 0)
        for name in ("vr", "pos", "val", "mem", "mine", "other"):
            if name in kw:
                setattr(op, name, ctypes.addressof(kw[name]))
        self._ops.append(op)
        self._meta.append((kind, ci, what, kw.get("after", False)))

    def add_set(self, inputs) -> None:
        ci, which = inputs.comp, inputs.which
        io = self.io[ci]
        vrs = io.in_vrs if which is None else [io.in_vrs[p] for p in which]
        if not vrs:
            return
        c = self._counter(ci)
        full = which is None
        mine, other = (0, 1) if full else (1, 0)
        self._add(SET, ci, "setReal", n=len(vrs), vr=self._array(ctypes.c_uint, vrs),
                  pos=self._array(ctypes.c_ssize_t, inputs.positions),
                  val=self._array(ctypes.c_double, [0.0] * len(vrs)), mem=self._memory(ci, which, len(vrs)),
                  mine=ctypes.c_longlong.from_buffer(c, 8 * mine), other=ctypes.c_longlong.from_buffer(c, 8 * other))

    def add_get(self, ci, read, a=0, b=0, publish=0, after=False) -> None:
        """A read into the buffer (``after``: after the step, the FMU then at t + h)."""
        if read is Read.NONE:
            return
        io = self.io[ci]
        lo, hi = self.sched.span_of(ci, read, a, b)
        if read is Read.ALL and hi == lo:
            return  # get_outputs of no output makes no call
        vrs = io.out_vrs[lo - self.sched.offsets[ci]:hi - self.sched.offsets[ci]]
        self._add(GET, ci, "output evaluation", n=len(vrs), lo=lo, publish=publish, after=after,
                  vr=self._array(ctypes.c_uint, vrs), val=self._array(ctypes.c_double, [0.0] * len(vrs)))

    def add_fetch(self, ci, read, a=0, b=0, publish=1) -> None:
        if read is Read.NONE:
            return
        lo, hi = self.sched.span_of(ci, read, a, b)
        if hi > lo:
            self._add(FETCH, ci, "", n=hi - lo, lo=lo, publish=publish)

    def add_step(self, ci) -> None:
        self._add(DO, ci, "doStep")

    def cut(self, segments) -> None:
        """The operations added since the last cut end a segment of ``segments``."""
        start = sum(b - a for seg in (self.resolve_segments, self.step_segments) for a, b in seg)
        segments.append((start, len(self._ops)))

    def freeze(self, shared=None) -> Plan:
        self.array = (_Op * max(1, len(self._ops)))(*self._ops)
        self.need = self.sched.total  # the buffer's length: every position an operation names is below it
        if shared is not None:
            self.shared, self.width = ctypes.addressof(shared.arr), shared.width * 8
        return self

    # -- running -------------------------------------------------------------------------------
    def _bases(self, r):
        if not self.shared:
            return 0, 0
        return self.shared + (r % 2) * self.width, self.shared + ((r + 1) % 2) * self.width

    def run(self, a, b, buf, t, h, r, ended=None):
        """Operations a..b-1; what a failed call means is decided as LocalFMU does. The
        components that asked to end the run in this step go into ``ended``; the first such
        request is returned."""
        fn, arr, status = self._fn, self.array, self._status
        base_k, base_k1 = self._bases(r)
        first, i = None, a
        while True:
            i = fn(arr, i, b, buf, self.need, base_k, base_k1, t, h, ctypes.addressof(status))
            if i >= b:
                return first
            kind, ci, what, after = self._meta[i]
            comp, st = self.comps[ci], status.value
            if kind == DO:  # as LocalFMU.step: the instance is at t while it steps, at t + h after
                comp.t = t
                try:
                    comp.step_failed(st, t, h)
                    comp.t = t + h
                except TerminationRequested as exc:  # the others still reach t + h
                    first = first or exc
                    if ended is not None:
                        ended.add(ci)
            else:
                if after and (ended is None or ci not in ended):
                    comp.t = t + h
                comp._status(what, st)
            comp._logged.value = 1 if comp.errors else 0  # what LocalFMU looks at after each call
            i += 1

    def resolve(self, buf, k, sync=None):
        for j, (a, b) in enumerate(self.resolve_segments):
            if j and sync is not None:
                sync()
            self.run(a, b, buf, 0.0, 0.0, k)

    def step(self, buf, t, h, k, sync=None):
        first, ended = None, set()
        for j, (a, b) in enumerate(self.step_segments):
            if j and sync is not None:
                sync()
            first = self.run(a, b, buf, t, h, k, ended) or first
            if j == 0:  # every FMU is at t + h now, those that ended at their end
                for ci in self.local:
                    if ci not in ended:
                        self.comps[ci].t = t + h
        if first is not None:
            raise first

    def release(self) -> None:
        """The loop ends: what the FMUs hold is no longer what the Python side last set."""
        for ci in self.local:
            self.comps[ci].forget_inputs()


def eligible(master, local) -> bool:
    if library() is None or master.ordering != "jacobi" or any(master.schedule.fused):
        return False
    comps = master.comps
    if not all(getattr(comps[ci], "fast_io", None) is not None and comps[ci].fast_io() is not None for ci in local):
        return False
    return all(st.inputs.plain for st in master.schedule.stage_io) and all(io.plain for io in master.schedule.step_io)


def plan(master):
    """The single-process master's plan, or None where the Python loop runs."""
    local = list(range(len(master.comps)))
    if not eligible(master, local):
        return None
    p, sched = Plan(master, local), master.schedule
    for st in sched.stage_io:
        p.add_set(st.inputs)
        p.add_get(st.comp, st.read, st.a, st.b)
    p.cut(p.resolve_segments)
    for io in sched.step_io:
        p.add_set(io)
    for ci in local:
        p.add_step(ci)
    for ci in local:
        p.add_get(ci, sched.after_step[ci], after=True)
    p.cut(p.step_segments)
    return p.freeze()


def plan_partition(master, waves):
    """A partitioned worker's plan (``master.local``, ``master.foreign``, its waves)."""
    local, is_local = master.local, master.is_local
    if not eligible(master, local):
        return None
    p, sched = Plan(master, local), master.schedule
    io = sched.stage_io
    for wave in waves:
        for j in wave:
            st = io[j]
            if is_local[st.comp]:
                p.add_set(st.inputs)
                p.add_get(st.comp, st.read, st.a, st.b, publish=1)
        p.cut(p.resolve_segments)
        for j in wave:
            st = io[j]
            if not is_local[st.comp]:
                p.add_fetch(st.comp, st.read, st.a, st.b, publish=1)
    p.cut(p.resolve_segments)
    for inp in sched.step_io:
        if is_local[inp.comp]:
            p.add_set(inp)
    for ci in local:
        p.add_step(ci)
    for ci in local:
        p.add_get(ci, sched.after_step[ci], publish=2, after=True)
    p.cut(p.step_segments)
    for ci in master.foreign:
        p.add_fetch(ci, sched.after_step[ci], publish=2)
    p.cut(p.step_segments)
    return p.freeze(master.shared)
