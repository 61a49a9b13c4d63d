"""Thin pythonfmu adapter shared by every FMU of the project (pythonfmu for FMI 2.0,
pythonfmu3 for FMI 3.0: :mod:`fmus.flavour`).

An FMU declares its variables once in a table of :class:`Var` (name, type, causality, start,
unit, description and, for outputs, the inputs they depend on directly). The adapter
registers them, keeps their values in one list at their value references, recomputes
outputs lazily when an input or the state changed, saves/restores the whole state (internal
state included) for fmi2GetFMUstate/SetFMUstate, and turns a Python exception into an FMU log message naming the
instance, the simulation time and the error (pythonfmu would otherwise report a bare
"fatal").

This file and :mod:`fmus.layout` (the variable table, slots, parts and call plans) are
bundled into every FMU under a content-hashed package name (see :mod:`fmus.build`); they
import nothing else of the project.
"""

from __future__ import annotations

import math
import os
import traceback

from cosim_core.failure import failure_line
from fmus import names
from fmus.arrays3 import Fmi3Arrays
from fmus.flavour import FMI, Boolean, Causality, Dimension, Initial, Integer, Real, Slave, Status, String, Variability
from fmus.fmustate import FmuState
from fmus.layout import CAST as _CAST
from fmus.layout import In, Out, P, Var, array, layout, read_plan, write_plan  # noqa: F401 (the table, re-exported)
from fmus.typed_io import TypedIO

_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}


class LawSlave(FmuState, TypedIO, Fmi3Arrays, Slave):
    """Base of the project's FMUs. Subclasses set VARS, DESCRIPTION, SLOTS and implement
    ``setup()`` (build the model from parameters, read from ``self.v``), ``compute(t)`` (all
    outputs from state and inputs), ``advance(t, h)`` and ``model_state()/restore_model_state()``.

    Values live in one list, ``self.fv``, at their value references (the VARS order); the hot
    path reads and writes it by position: ``SLOTS`` names the positions a model uses (a name or
    a tuple of consecutive names), ``self.S.<slot>`` is the int or slice. A master's call
    costs a slice of that list, no per-variable Python work.

    Each communication step computes what it needs once: ``compute`` when an output that
    depends on inputs is read after an input changed (setting the values an input already has
    changes nothing); with ``SPLIT``, ``compute_state(t)`` alone when a call reads only outputs
    that depend on the state (after doStep, before the master resolves feedthrough); doStep
    calls ``compute`` first only if ``COMPUTE_BEFORE_ADVANCE`` (``advance`` reads its results)
    and the outputs are stale."""

    VARS: list = []
    SLOTS: dict = {}
    # feedthrough outputs computed apart, each when its own inputs are final: name ->
    # (method, its inputs, its outputs); empty: one part, ``compute`` (which computes all)
    PARTS: dict = {}
    DESCRIPTION = ""
    SPLIT = False  # compute_state(t) computes the state-only outputs (exactly as compute does)
    COMPUTE_BEFORE_ADVANCE = True
    _layouts: dict = {}

    @classmethod
    def slots(cls) -> dict:
        """The slot table (``SLOTS``; a class whose names vary by subclass returns its own)."""
        return cls.SLOTS

    @classmethod
    def _layout(cls):
        """What depends on the class only, made once per class (:func:`fmus.layout.layout`)."""
        lay = LawSlave._layouts.get(cls)
        if lay is None:
            lay = LawSlave._layouts[cls] = layout(cls.__name__, cls.VARS, cls.slots(), cls.PARTS, cls.SPLIT)
        return lay

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = self.DESCRIPTION
        self.author = "formation-cosim"
        self.license = "MIT"
        lay = self._layout()
        self._names, self.S = lay["names"], lay["slots"]
        self.fv: list = [_CAST[var.type](var.start) for var in self.VARS]
        self.t = 0.0
        self._t_ref, self._h_ref, self._n, self._t_end = 0.0, None, 0, None
        # what is stale: every output (an input or the state changed), or the outputs that depend
        # on the state only (the state changed: after doStep, a state restored, initialisation)
        self._parts = lay["parts"]
        self._stale = [True] * len(self._parts)  # per part: its outputs need computing
        self._dirty_state = True
        self._ready = False
        self._failed = False
        self._get_plans: dict = {}
        self._set_plans: dict = {}
        # portable mode (parameter io.portable): the outputs that depend on inputs are held
        self._held = False
        self._held_idx = [i for i, var in enumerate(self.VARS) if var.causality == "output" and var.depends]
        if FMI == 3:  # arrays, FMI 3.0's time last (fmus/arrays3.py)
            self._register3(Real, Causality, Variability, Dimension)
            return
        for i, var in enumerate(self.VARS):
            self._register(var, i)
        if [var.value_reference for var in self.vars.values()] != list(range(len(self.VARS))):
            raise TypeError(f"{type(self).__name__}: value references are not the VARS positions")

    @property
    def v(self) -> dict:
        """The values by name (a copy: for ``setup`` and tests; the hot path uses ``fv``)."""
        return dict(zip(self._names, self.fv))

    # -- registration -------------------------------------------------------------------
    def _register(self, var: Var, i: int) -> None:
        """``var``, at position ``i`` of the table, registered with pythonfmu."""
        self.register_variable(_TYPES[var.type](var.name, start=self.fv[i], **self._variable_kw(var, i)), nested=False)

    def _variable_kw(self, var: Var, i: int) -> dict:
        kw = {"causality": getattr(Causality, var.causality), "description": var.description or None}
        if var.causality == "parameter":
            kw["variability"] = Variability.tunable if var.tunable else Variability.fixed
            kw["setter"] = self._setter(i, var.type)
        elif var.causality == "input":
            kw["setter"] = self._setter(i, var.type)
        else:
            kw["initial"] = Initial.exact
        if var.type in ("Integer", "Boolean", "String") and var.causality != "parameter":
            kw["variability"] = Variability.discrete
        if var.causality == "output":
            kw["getter"] = self._out_getter(i, var.depends is None)
        else:
            kw["getter"] = self._getter(i)
        return kw

    def _getter(self, i):
        return lambda: self.fv[i]

    def _out_getter(self, i, state_only):
        def get():
            self._fresh(state_only)
            return self.fv[i]
        return get

    def _fresh(self, state_only: bool) -> None:
        """Bring the outputs asked for up to date: only those of the state when that is all a
        call reads and the model computes them apart (``compute_state``)."""
        if not self._ready or self._failed or self._held:
            return
        if state_only and self.SPLIT:
            if self._dirty_state:
                self._refresh_state()
        elif True in self._stale:
            self._refresh()

    def _setter(self, i, vtype):
        cast = _CAST[vtype]
        parts = self._layout()["part_in"][i]

        def set_(value):
            value = cast(value)
            if self.fv[i] != value:
                self.fv[i] = value
                for p in parts:
                    self._stale[p] = True
        return set_

    # -- the FMI boundary -----------------------------------------------------------------------
    # pythonfmu 0.7.0 (PySlaveInstance.cpp, handle_py_exception) answers ANY Python exception
    # raised out of a method it calls by releasing the class, the instance and its log queue
    # (cleanPyObject) and throwing a C++ error that fmi2.cpp turns into fmi2Error; the host
    # still holds the instance and its next call uses the freed objects (segfault). So nothing
    # may leave these methods: every entry point pythonfmu calls is overridden here and catches
    # BaseException (KeyboardInterrupt and SystemExit included), logs it with fmi2Error status
    # (the host sees it on the same call), and returns a value of the shape the C++ side reads
    # (a list of nvr items for getters). The master re-raises an interrupt it finds in that log.

    # the value references of a call are planned once per distinct list (a master asks for the
    # same lists every step): runs of consecutive references become slices of ``fv``
    def _get_plan(self, vrs):
        """The plan of a get of ``vrs``, kept under ``vrs`` (FMI 3.0: references of scalars or
        whole arrays, turned into the table's positions here: fmus/arrays3.py)."""
        pos, n = (self._positions(vrs) if FMI == 3 else vrs), len(self.VARS)
        if n in pos:  # FMI 3.0's time (the last reference): the others as planned, time from self.t
            read, state, parts = read_plan(self._layout(), [vr for vr in pos if vr != n], self.SPLIT)
            at = [vr == n for vr in pos]

            def with_time(fv):
                it = iter(read(fv))
                return [self.t if is_t else next(it) for is_t in at]
            plan = self._get_plans[tuple(vrs)] = (with_time, state, parts)
            return plan
        plan = self._get_plans[tuple(vrs)] = read_plan(self._layout(), pos, self.SPLIT)
        return plan

    def get_real(self, vrs):
        try:  # the hot path of every step: _fresh inlined
            read, state, parts = self._get_plans.get(tuple(vrs)) or self._get_plan(vrs)
            if self._ready and not self._failed and not self._held:
                if state and self._dirty_state:
                    self._refresh_state()
                stale = self._stale
                for p in parts:
                    if stale[p]:
                        self._refresh_part(p)
            return read(self.fv)
        except BaseException as exc:
            self._fail("getReal", self.t, exc)
            return [math.nan] * len(vrs)

    def _set_plan(self, vrs):
        plan = self._set_plans[tuple(vrs)] = write_plan(self._layout(), self._positions(vrs) if FMI == 3 else vrs)
        return plan

    def set_real(self, vrs, values):
        try:
            one, runs = self._set_plans.get(tuple(vrs)) or self._set_plan(vrs)
            fv, stale = self.fv, self._stale
            if one is not None:  # the values a call sets lie side by side (the usual case)
                dst, parts = one
                if fv[dst] != values:  # the same values change nothing
                    fv[dst] = values
                    for p in parts:
                        stale[p] = True
                return
            for dst, src, parts in runs:
                part = values[src]
                if fv[dst] != part:
                    fv[dst] = part
                    for p in parts:
                        stale[p] = True
        except BaseException as exc:
            self._fail("setReal", self.t, exc)

    get_float64, set_float64 = get_real, set_real  # FMI 3.0's names of the calls (pythonfmu3)

    # -- FMI callbacks ---------------------------------------------------------------------
    def _fail(self, where: str, t: float, exc: BaseException) -> None:
        self._failed = True
        try:
            tb = "".join(traceback.format_exception(exc))
            text = f"{failure_line(type(self).__name__, self.instance_name, where, t, exc)}\n{tb}"
        except BaseException:  # even formatting failed: log the bare minimum, never raise
            text = f"instance failed in {where}"
        # pythonfmu hands the text to fmi2CallbackLogger as its printf format (FMI 2.0 says the
        # message is one); a host that formats it (fmpy's logger proxy, any C host) would read
        # varargs for a '%': crash. The FMU's loader relays every message as text; without it
        # (FORMATION_NO_LIBPYTHON=1, Windows) it is escaped here.
        lib = names.pythonfmu_library(type(self).__name__)
        relayed = FMI == 3 or (  # an FMI 3.0 message is text, never a format
            self.resources and os.path.isfile(os.path.join(self.resources, os.pardir, "binaries", "linux64", lib)))
        self.log(text if relayed else text.replace("%", "%%"), Status.error, "logStatusError")

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        try:
            self.t = float(start_time)
        except BaseException as exc:
            self._fail("setupExperiment", 0.0, exc)

    def enter_initialization_mode(self):  # parameters are read at exit (setup)
        pass

    def exit_initialization_mode(self):
        try:
            self.setup()
            self._ready = True
            self._refresh()
            self._held = bool(self.v.get("io.portable", False))
            if self._held:
                self.held_start()
        except BaseException as exc:
            self._fail("exitInitializationMode", self.t, exc)

    def _refresh(self) -> None:
        try:
            self.compute(self.t)
        except BaseException as exc:
            self._fail("output evaluation", self.t, exc)
            for i in self._layout()["real_out"]:
                self.fv[i] = math.nan
        self._stale = [False] * len(self._parts)
        self._dirty_state = False

    def _refresh_part(self, p: int) -> None:
        """The outputs of one part (all of them for a one-part model)."""
        method, outs = self._parts[p]
        if method is None:
            self._refresh()
            return
        try:
            getattr(self, method)(self.t)
        except BaseException as exc:
            self._fail("output evaluation", self.t, exc)
            for i in outs:
                if isinstance(self.fv[i], float):
                    self.fv[i] = math.nan
        self._stale[p] = False

    def _refresh_state(self) -> None:
        try:
            self.compute_state(self.t)
        except BaseException as exc:
            self._fail("output evaluation", self.t, exc)
            for i in self._layout()["real_state_out"]:
                self.fv[i] = math.nan
        self._dirty_state = False

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            if self._failed:
                return False
            # a master that accumulates its time (t += h: ecos) drifts from t0 + n h by a few
            # ulps: snapped to this FMU's own clock, time events (the cart's turns, an attack's
            # onset) fall on the same step in every master
            # (and a master that counts integer nanoseconds, libcosim, hands over steps and
            # times a few ulps off t0 + n h)
            end, h_ref = self._t_end, self._h_ref
            if end is not None and abs(step_size - h_ref) <= 1e-9 * h_ref \
                    and abs(current_time - end) <= 1e-9 * max(1.0, abs(end)):
                current_time, step_size = end, h_ref
            self.t = current_time
            if self._held:
                return self._held_step(current_time, step_size)
            if self.COMPUTE_BEFORE_ADVANCE and True in self._stale:
                self.compute(current_time)
                self._stale = [False] * len(self._parts)
                self._dirty_state = False
            self.advance(current_time, step_size)
            self._clock(current_time, step_size)
            self._stale = [True] * len(self._parts)
            self._dirty_state = True
            return True
        except BaseException as exc:
            self._fail("doStep", current_time, exc)
            return False

    def _clock(self, current_time: float, step_size: float) -> None:
        """Time after the step as a master computes it (t0 + n h), not by accumulating h."""
        if step_size == self._h_ref and current_time == self._t_end:
            self._n += 1
        else:
            self._t_ref, self._h_ref, self._n = current_time, step_size, 1
        self.t = self._t_end = self._t_ref + self._n * self._h_ref

    def _held_step(self, current_time: float, step_size: float) -> bool:
        """Portable mode: every output from the state and the inputs at t_k (compute), the
        step, then the state-only outputs at t_k+1; the others keep their t_k values until
        the next step, whatever is set meanwhile."""
        fv = self.fv
        self._refresh()
        held = [fv[i] for i in self._held_idx]
        self.advance(current_time, step_size)
        self._clock(current_time, step_size)
        self._refresh_state()
        for i, x in zip(self._held_idx, held):
            fv[i] = x
        return not self._failed

    def held_start(self) -> None:
        """Portable mode starts (after the outputs at initialisation were computed)."""

    def terminate(self):
        pass

    # -- to implement -----------------------------------------------------------------------
    def setup(self) -> None:
        raise NotImplementedError

    def compute(self, t: float) -> None:
        raise NotImplementedError

    def compute_state(self, t: float) -> None:
        self.compute(t)

    def advance(self, t: float, h: float) -> None:
        raise NotImplementedError

    def model_state(self):
        raise NotImplementedError

    def restore_model_state(self, s) -> None:
        raise NotImplementedError
