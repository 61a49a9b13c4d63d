"""The component protocol of the co-simulation master, and its local-FMU implementation.

The master only talks to :class:`Component`: ``setup`` / ``set_inputs`` / ``step`` /
``get_outputs`` / ``terminate``, with variables addressed by position in lists fixed at
setup (value references are resolved once). A local FMU is one implementation; the bridges
add remote ones without any change to the master.
"""

from __future__ import annotations

import ctypes
import logging
import os
from pathlib import Path

from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackFunctions,
)
from fmpy.logging import addLoggerProxy

from .context import CONTEXT
from .errors import ComponentError, SystemDescriptionError, TerminationRequested
from .fastloop import FastIO
from .fmi_callbacks import LOGGER, _memory_callbacks, route
from .fmi_io import groups, pointer_args, raw
from .fmu_log import FMULog
from .model import TYPES, VarInfo, describe_fmu, fmi_type  # noqa: F401 (VarInfo, describe_fmu: re-exported)
from .protocol import Component, SupportsStats  # noqa: F401 (re-exported)
from .safezip import display, extracted_once

logger = logging.getLogger(__name__)


class LocalFMU(FMULog, Component):
    """A co-simulation FMU run in this process through fmpy's FMU2Slave."""

    typed = True  # every FMI type crosses set_inputs/get_outputs (remote components: Real only)
    split_reads = True  # state-only and feedthrough outputs can be read apart (parts)
    lazy_outputs = True  # recorded outputs no input reads are read at recording instants only

    def __new__(cls, name: str, path):
        if cls is LocalFMU and describe_fmu(str(path))[0].fmiVersion.startswith("3"):
            from .component3 import LocalFMU3  # an FMI 3.0 FMU: the same component, FMI 3.0's calls

            cls = LocalFMU3
        return super().__new__(cls)

    def __init__(self, name: str, path):
        self.name, self.path = name, str(path)
        self.md, self.variables = describe_fmu(self.path)
        if self.md.coSimulation is None:
            raise SystemDescriptionError(f"{display(self.path)}: not a co-simulation FMU")
        self.fmu, self._kept = None, False  # _kept: terminated, kept for a reset (terminate(keep=True))
        self._comp, self._n_in, self._n_out = None, 0, 0
        self._raw_set = self._raw_get = self._raw_do = self._refuse
        self.messages: list[str] = []
        self.errors: list[str] = []
        self._logged = ctypes.c_int(0)  # an error logged and not yet looked at (fastloop.c reads it)
        self.t = 0.0

    def setup(self, start_time, stop_time, parameters, inputs, outputs):
        self.t = start_time
        unknown = [n for n in parameters if n not in self.variables]
        if unknown:
            raise SystemDescriptionError(
                f"component '{self.name}': no variable named {unknown[0]!r} in {Path(self.path).name} "
                f"(parameters: {', '.join(n for n, v in self.variables.items() if v.causality == 'parameter')})")
        if self._kept and self._reset(start_time, stop_time, parameters):
            self._prepare_io(inputs, outputs)
            return
        self._load()
        try:
            self._instantiate()
            self._initialise(start_time, stop_time, parameters)
            if self.errors and self._slave_failed():
                self._check("initialisation")
        except ComponentError:
            self._free()
            raise
        except Exception as exc:
            self._free()
            self._fail("initialisation", exc)
        self._prepare_io(inputs, outputs)

    _slave_class = FMU2Slave

    def _load(self):
        """The FMU's library loaded (fmpy), its callbacks made: ``self.fmu``, not instantiated."""
        self._make_callbacks()
        unzipped = extracted_once(self.path)
        cwd = os.getcwd()
        try:
            self.fmu = self._slave_class(guid=self.md.guid, unzipDirectory=unzipped,
                                         modelIdentifier=self.md.coSimulation.modelIdentifier,
                                         instanceName=self.name)
        except Exception as exc:  # no binary for this platform, a library that does not load
            # fmpy changes into the binaries' folder to load them and stays there when that fails:
            # the folder goes with the extraction, and a process in a removed folder loads no FMU
            os.chdir(cwd)
            fmu = display(self.path)  # the file the user gave, never the extraction folder
            detail = str(exc).replace(unzipped + os.sep, f"{fmu}!").replace(unzipped, fmu)
            raise SystemDescriptionError(f"component '{self.name}': {fmu} cannot be loaded on this platform "
                                         f"({type(exc).__name__}: {detail})") from None

    def _make_callbacks(self):
        self.callbacks = fmi2CallbackFunctions()
        # the process keeps the callbacks (context.py) until the instance is freed; the logger reaches
        # it through a weak reference, so a run's components are freed with the run (a bound
        # method here kept every component of every run alive: campaigns slowed down run by run);
        # one logger for all instances, routed by componentEnvironment (fmpy's proxy keeps one)
        self.callbacks.logger = LOGGER
        self.callbacks.componentEnvironment = route(self)
        self.callbacks.allocateMemory, self.callbacks.freeMemory = _memory_callbacks()
        addLoggerProxy(ctypes.byref(self.callbacks))  # formats the printf-style messages in C
        CONTEXT.callbacks.append(self.callbacks)

    def _instantiate(self):
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)

    def _initialise(self, start_time, stop_time, parameters):
        """From instantiated (or reset) to stepping: the experiment, the parameters, initialisation."""
        self.fmu.setupExperiment(startTime=start_time, stopTime=stop_time)
        self.fmu.enterInitializationMode()
        self._apply(parameters)
        self.fmu.exitInitializationMode()

    def _prepare_io(self, inputs, outputs):
        self.in_vrs = [self.variables[n].vr for n in inputs]
        self.out_vrs = [self.variables[n].vr for n in outputs]
        self.in_kinds = [fmi_type(self.variables[n].type) for n in inputs]
        self.out_kinds = [fmi_type(self.variables[n].type) for n in outputs]
        # the hot loop calls the FMI functions directly on arrays allocated once (fmpy's wrappers
        # allocate and check per call); all-Real lists (this project's FMUs) take one call each
        dll, c = self.fmu.dll, self.fmu.component
        self._comp = c
        # functions over the raw addresses, their arguments ctypes objects made once (fmi_io.raw:
        # no conversion per call; doStep's times change each call: typed); a pythonfmu FMU takes
        # the GIL in each call anyway, so its calls are made without releasing it (PYFUNCTYPE: no
        # release/re-acquire round per call); any other FMU's calls release it, as fmpy's do, so
        # other threads run while it computes
        proto = ctypes.PYFUNCTYPE if self._python_fmu() else ctypes.CFUNCTYPE
        do = proto(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
        self._raw_set, self._raw_get = raw(dll, "fmi2SetReal", proto), raw(dll, "fmi2GetReal", proto)
        self._raw_do = do(ctypes.cast(dll.fmi2DoStep, ctypes.c_void_p).value)
        self._n_in, self._n_out = len(self.in_vrs), len(self.out_vrs)
        self._in_vr = (ctypes.c_uint * max(1, self._n_in))(*self.in_vrs)
        self._in_val = (ctypes.c_double * max(1, self._n_in))()
        self._out_vr = (ctypes.c_uint * max(1, self._n_out))(*self.out_vrs)
        self._out_val = (ctypes.c_double * max(1, self._n_out))()
        # outputs that depend on the state only come first when the master asks so (it reads
        # them alone after a step, the others by stage ranges when it resolves feedthrough)
        n_state = 0
        while n_state < len(outputs) and self.variables[outputs[n_state]].depends == ():
            n_state += 1
        self._n_state = n_state
        self._st_val = (ctypes.c_double * max(1, n_state))()
        at = ctypes.addressof  # the arrays live as long as this component's I/O plan
        self._args_in = pointer_args(c, at(self._in_vr), self._n_in, at(self._in_val))
        self._args_out = pointer_args(c, at(self._out_vr), self._n_out, at(self._out_val))
        self._args_st = pointer_args(c, at(self._out_vr), n_state, at(self._st_val))
        self._ranges = {}  # (first, end) -> the arrays of get_range
        self._some = {}  # input positions -> [values last set, the one Real group or None, groups]
        self._last_in = None  # the input values last set: setting them again is skipped
        self._extra_plans = {}
        self._real_in = all(k == "Real" for k in self.in_kinds)
        self._real_out = all(k == "Real" for k in self.out_kinds)
        self._proto = proto
        self._in_groups = groups(dll, c, "Set", self.in_vrs, self.in_kinds, proto)
        self._out_groups = groups(dll, c, "Get", self.out_vrs, self.out_kinds, proto)

    def _python_fmu(self) -> bool:
        """Built with pythonfmu (its binary runs the model in this interpreter)."""
        return (Path(extracted_once(self.path)) / "resources" / "slavemodule.txt").is_file()

    def _apply(self, values: dict):
        for name, value in values.items():
            v = self.variables[name]
            kind = fmi_type(v.type)
            if kind == "Real":
                self.fmu.setReal([v.vr], [float(value)])
            elif kind == "Integer":
                self.fmu.setInteger([v.vr], [int(value)])
            elif kind == "Boolean":
                self.fmu.setBoolean([v.vr], [bool(value)])
            else:
                self.fmu.setString([v.vr], [str(value)])

    def set_inputs(self, values, which=None):
        """Set the inputs (``values`` in the order of ``inputs``), or with ``which`` (a tuple of
        input positions) those inputs only, ``values`` in that order."""
        # FMI 2.0: an input keeps its value until it is set again, so setting the values it
        # has is a call that changes nothing; it is not made
        if which is not None:
            self._set_some(which, values)
            return
        if values == self._last_in:
            return
        for plan in self._some.values():  # what subsets set last is no longer known to be current
            plan[0] = None
        if self._real_in:
            if self._n_in:
                self._in_val[: self._n_in] = values
                status = self._raw_set(*self._args_in)
                if status or self.errors:
                    self._status("setReal", status)
            self._last_in = values
            return
        self._set_groups(self._in_groups, values)
        self._last_in = values

    def _set_some(self, which, values):
        plan = self._some.get(which)
        if plan is None:
            kinds = [self.in_kinds[p] for p in which]
            gs = groups(self.fmu.dll, self._comp, "Set", [self.in_vrs[p] for p in which], kinds, self._proto)
            fast = gs[0] if len(gs) == 1 and gs[0].kind == "Real" else None
            plan = self._some[which] = [None, fast, gs]  # values last set, the one Real group, groups
        if plan[0] == values:
            return
        self._last_in = None  # the full list last set is no longer what the FMU holds
        g = plan[1]
        if g is not None:
            g.val[: g.n] = values
            status = g.fn(*g.args)
            if status or self.errors:
                self._status("setReal", status)
        else:
            self._set_groups(plan[2], values)
        plan[0] = values

    def _set_groups(self, gs, values):
        """One fmi2Set<Type> call per group, each value converted to its C type."""
        for g in gs:
            for j, p in enumerate(g.positions):
                g.val[j] = g.to_c(values[p])
            self._status(f"set{g.kind}", g.call())

    def step(self, t, h):
        self.t = t
        status = self._raw_do(self._comp, t, h, 1)
        if status or self.errors:
            self.step_failed(status, t, h)
        self.t = t + h  # the instance is at t + h: a failure read after the step is said at that time

    def step_failed(self, status, t, h):
        """A step from t answered ``status`` or logged an error: what that means."""
        if status == 2:  # fmi2Discard: a request to terminate, or a step the FMU rejects
            self._discarded(t, h)
        self._status("doStep", status)

    def fast_io(self) -> FastIO | None:
        """This FMU as the C loop calls it (:mod:`.fastloop`); None unless its inputs and
        outputs are all Real."""
        if self.fmu is None or not (self._real_in and self._real_out):
            return None
        return self._fast_io(("fmi2SetReal", "fmi2GetReal", "fmi2DoStep"))

    def _fast_io(self, names, **extra) -> FastIO:
        """The FastIO of the C functions ``names`` (set, get, doStep) of this instance."""
        dll = self.fmu.dll
        fns = [ctypes.cast(getattr(dll, n), ctypes.c_void_p).value for n in names]
        self._logged.value = 1 if self.errors else 0
        return FastIO(*fns, self._comp, self.in_vrs, self.out_vrs, int(self._proto is not ctypes.PYFUNCTYPE),
                      ctypes.addressof(self._logged), **extra)

    def forget_inputs(self) -> None:
        """Inputs were set by another caller (the C loop): the values last set here are not known."""
        self._last_in = None
        for plan in self._some.values():
            plan[0] = None

    def _discarded(self, t, h):
        # pythonfmu answers every do_step that returns False with fmi2Discard and fmi2Terminated;
        # this project's slaves return False only after logging their failure: a failure
        if self.errors and self._slave_failed():
            self._check("doStep")
        try:
            terminated = bool(self.fmu.getBooleanStatus(3))  # fmi2Terminated
        except Exception:  # fmi2GetBooleanStatus not answered: a rejected step
            terminated = False
        if terminated:
            try:
                when = float(self.fmu.getRealStatus(2))  # fmi2LastSuccessfulTime
            except Exception:
                when = t + h
            if not t <= when <= t + h:
                when = t + h
            self.errors.clear()
            self.t = when
            raise TerminationRequested(self.name, when)
        self._check("doStep")
        raise ComponentError(self.name, t, f"doStep returned fmi2Discard: the FMU rejected the step of {h:g} s "
                                           f"(this master does not repeat a step with a smaller size)")

    def get_state_outputs(self):
        """The leading outputs that depend on the state only."""
        n = self._n_state
        status = self._raw_get(*self._args_st)
        if status or self.errors:
            self._status("output evaluation", status)
        return self._st_val[:n]

    def get_range(self, a: int, b: int):
        """The outputs at positions a..b-1 (all Real): one call on arrays made once per range."""
        plan = self._ranges.get((a, b))
        if plan is None:
            vr = (ctypes.c_uint * (b - a))(*self.out_vrs[a:b])
            val = (ctypes.c_double * (b - a))()
            plan = self._ranges[(a, b)] = (pointer_args(self._comp, ctypes.addressof(vr), b - a,
                                                        ctypes.addressof(val)), b - a, val, vr)
        args, n, val, _ = plan
        status = self._raw_get(*args)
        if status or self.errors:
            self._status("output evaluation", status)
        return val[:n]

    def get_outputs(self):
        if self._real_out:
            if not self._n_out:
                return []
            status = self._raw_get(*self._args_out)
            if status or self.errors:
                self._status("output evaluation", status)
            return self._out_val[: self._n_out]
        out = [None] * self._n_out
        for g in self._out_groups:
            self._status(f"get{g.kind}", g.call())
            conv, val = g.from_c, g.val
            for j, p in enumerate(g.positions):
                out[p] = conv(val[j])
        return out

    def _live(self):
        if self.fmu is None:
            self._refuse()
        return self.fmu

    def get_extra(self, names):
        """Values of outputs read at recording instants only: one call per FMI type, on
        arrays allocated at the first call for that list of names."""
        self._live()
        key = tuple(names)
        plan = self._extra_plans.get(key)
        if plan is None:
            kinds = [fmi_type(self.variables[n].type) for n in names]
            plan = self._extra_plans[key] = groups(self.fmu.dll, self._comp, "Get",
                                                   [self.variables[n].vr for n in names], kinds, self._proto)
        if len(plan) == 1 and plan[0].in_order:
            g = plan[0]
            status = g.call()
            if status or self.errors:
                self._status(f"get{g.kind}", status)
            return g.values()
        out = [None] * len(names)
        for g in plan:
            status = g.call()
            if status or self.errors:
                self._status(f"get{g.kind}", status)
            for p, x in zip(g.positions, g.values()):
                out[p] = x
        return out

    def get_state(self):
        return self._live().getFMUState()

    def set_state(self, state):
        self._live().setFMUState(state)

    def _refuse(self, *args):
        raise ComponentError(self.name, self.t, "no FMU instance (not set up, or freed by terminate): "
                                                "it takes no calls")

    def _free(self):
        # the raw entry points of the hot loop go first: a call after this raises, it never
        # reaches a freed instance
        self._raw_set = self._raw_get = self._raw_do = self._refuse
        fmu, self.fmu = self.fmu, None
        if fmu is not None and fmu.component is not None:
            try:
                fmu.freeInstance()
            except Exception:  # nothing left to save; the instance may live on, so do its callbacks
                logger.debug("freeInstance %s failed", self.name, exc_info=True)
                return
        callbacks = getattr(self, "callbacks", None)
        live = CONTEXT.callbacks
        for i in range(len(live) - 1, -1, -1):  # by identity: an instance freed releases its structure
            if live[i] is callbacks:
                del live[i]

    def terminate(self, keep: bool = False):
        """fmi2Terminate, then fmi2FreeInstance; with ``keep`` the instance is kept for the next
        :meth:`setup`, which resets it (fmi2Reset) instead of instantiating anew."""
        if self._kept:  # terminated already (kept for a reset): freed, not terminated again
            self._kept = False
            self._free()
            return
        if self.fmu is not None and self.fmu.component is not None:
            try:
                self.fmu.terminate()
                self._kept = keep
            except Exception:  # an instance that failed may refuse; nothing left to save
                logger.debug("terminate %s failed", self.name, exc_info=True)
        if not self._kept:
            self._free()

    def _reset(self, start_time, stop_time, parameters) -> bool:
        """A kept instance reset and initialised with ``parameters`` (FMI 2.0: fmi2Reset from the
        terminated state); False, the instance freed, if it refuses (a fresh one is made)."""
        self._kept = False
        self.errors.clear()
        self.messages.clear()  # a failure's detail quotes this run's messages, never the last run's
        try:
            self.fmu.reset()  # pythonfmu: a new slave object of the model's class, as instantiate makes
            self._initialise(start_time, stop_time, parameters)
            if not (self.errors and self._slave_failed()):
                return True
        except Exception:
            logger.debug("reset %s failed", self.name, exc_info=True)
        self._interrupt_in_log()  # an interrupt the FMU caught is raised again, as on a fresh instance
        self._free()
        self.errors.clear()
        return False

    def __del__(self):
        try:
            self._free()
        except Exception:  # interpreter shutting down
            pass
