"""An FMI 3.0 co-simulation FMU run in this process: :class:`LocalFMU3`, the same component
as :class:`~.component.LocalFMU` for the master, through fmpy's FMU3Slave and FMI 3.0's own
calls.

- Every FMI 3.0 type: Float64/Float32, the eight integer types and Enumeration (the master's
  Integer), Boolean, String, and Binary (its hex text, as SSP writes it). Clocks are not
  exchanged.
- Arrays: each element is a variable of its own, ``<array>[i]`` (``[i,j]`` row-major, from 1);
  an array is set and read whole, the elements not connected keeping their values.
- Feedthrough: the ModelStructure's dependencies, per array (every element of an output depends
  on every element of the inputs it names).
- doStep's flags: ``terminateSimulation`` ends the run at ``lastSuccessfulTime`` as an FMI 2.0
  termination request does; ``eventHandlingNeeded`` of an FMU with ``hasEventMode`` (it is
  instantiated with event mode used) is handled at once: Event Mode, fmi3UpdateDiscreteStates
  until no update is needed, Step Mode. Early return is not allowed at instantiation (the master
  keeps its communication grid), so an early return is a failure.
- An FMU whose inputs and outputs are scalar Float64 runs in the master's C loop
  (:mod:`.fastloop`), the others in its Python loop; the results are the same.
"""

from __future__ import annotations

import ctypes
import os

from fmpy.fmi3 import FMU3Slave, fmi3IntermediateUpdateCallback, fmi3LogMessageCallback, fmi3ValueReference

from .component import LocalFMU
from .errors import ComponentError, TerminationRequested
from .fmi3_io import groups3
from .fmi_callbacks import _dispatch, route

MAX_EVENT_ITERATIONS = 1000  # fmi3UpdateDiscreteStates calls at one event before it is a failure


def _log3(env, status, category, message):
    _dispatch(env, None, status, category, message)


LOGGER3 = fmi3LogMessageCallback(_log3)  # one for the process: instanceEnvironment says whose message
NO_UPDATE = fmi3IntermediateUpdateCallback()  # no intermediate update is asked for


class LocalFMU3(LocalFMU):
    """A co-simulation FMU of FMI 3.0 run in this process through fmpy's FMU3Slave."""

    _slave_class = FMU3Slave

    def __init__(self, name: str, path):
        super().__init__(name, path)
        self._event_mode = bool(getattr(self.md.coSimulation, "hasEventMode", False))
        starts: dict = {}
        for v in self.variables.values():
            if v.array:
                starts.setdefault(v.vr, [None] * v.size)[v.index] = v.start
        self._arrays = starts  # vr -> the array's values as last set (its start values first)
        self._flags = (ctypes.c_bool * 3)()  # eventHandlingNeeded, terminateSimulation, earlyReturn
        self._last = ctypes.c_double()  # lastSuccessfulTime

    def _make_callbacks(self):
        self._env = route(self)
        self.callbacks = None

    def _instantiate(self):
        f = self.fmu
        resources = os.path.join(f.unzipDirectory, "resources") + os.path.sep
        f.component = f.fmi3InstantiateCoSimulation(
            self.name.encode("utf-8"), self.md.guid.encode("utf-8"), resources.encode("utf-8"), False, True,
            self._event_mode, False, (fmi3ValueReference * 0)(), 0, ctypes.c_void_p(self._env), LOGGER3, NO_UPDATE)
        if not f.component:
            self._check("fmi3InstantiateCoSimulation")
            raise ComponentError(self.name, self.t, "fmi3InstantiateCoSimulation returned NULL")

    def _initialise(self, start_time, stop_time, parameters):
        self.fmu.enterInitializationMode(startTime=start_time, stopTime=stop_time)
        self._apply(parameters)
        self.fmu.exitInitializationMode()
        if self._event_mode:  # with event mode used, initialisation ends in Event Mode
            self._update_discrete_states(start_time)
            self.fmu.enterStepMode()

    def _apply(self, values: dict):
        if not values:
            return
        names = list(values)
        gs = groups3(self.fmu.dll, self.fmu.component, "Set", [self.variables[n] for n in names], self._proto_of())
        vals = [values[n] for n in names]
        for g in gs:
            g.fill(self._arrays)
            self._status(f"set{g.base}", g.set(vals))
        self._remember(names, vals)

    def _proto_of(self):
        return ctypes.PYFUNCTYPE if self._python_fmu() else ctypes.CFUNCTYPE

    def _remember(self, names, vals):
        """The values of array elements just set (a later set of other elements keeps them)."""
        for n, x in zip(names, vals):
            v = self.variables[n]
            if v.array:
                self._arrays[v.vr][v.index] = x

    def _prepare_io(self, inputs, outputs):
        var = self.variables
        self.inputs, self.outputs = list(inputs), list(outputs)
        self.in_vrs, self.out_vrs = [var[n].vr for n in inputs], [var[n].vr for n in outputs]
        self.in_kinds, self.out_kinds = [var[n].type for n in inputs], [var[n].type for n in outputs]
        self._real_in = self._real_out = False  # the FMI 2.0 paths of LocalFMU never run
        self._proto = proto = self._proto_of()
        self._comp = c = self.fmu.component
        dll = self.fmu.dll
        self._in_groups = self._set_plan(list(range(len(inputs))))
        self._out_groups = groups3(dll, c, "Get", [var[n] for n in outputs], proto)
        n_state = 0
        while n_state < len(outputs) and var[outputs[n_state]].depends == ():
            n_state += 1
        self._n_state = n_state
        self._st_groups = groups3(dll, c, "Get", [var[n] for n in outputs[:n_state]], proto)
        self._ranges, self._some, self._extra_plans, self._last_in = {}, {}, {}, None
        do = proto(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool, ctypes.c_void_p,
                   ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p)
        self._raw_do = do(ctypes.cast(dll.fmi3DoStep, ctypes.c_void_p).value)
        at = ctypes.addressof
        self._do_flags = (at(self._flags), at(self._flags) + 1, at(self._flags) + 2, at(self._last))
        self._n_in, self._n_out = len(inputs), len(outputs)

    def _set_plan(self, positions) -> tuple:
        """(groups, names, partial, arrays): the fmi3Set calls of the inputs at ``positions``."""
        infos = [self.variables[self.inputs[p]] for p in positions]
        gs = groups3(self.fmu.dll, self.fmu.component, "Set", infos, self._proto)
        covered: dict = {}
        for v in infos:
            if v.array:
                covered.setdefault(v.vr, set()).add(v.index)
        partial = any(len(ix) < len(self._arrays[vr]) for vr, ix in covered.items())
        return gs, [self.inputs[p] for p in positions], partial, bool(covered)

    def set_inputs(self, values, which=None):
        if which is not None:
            plan = self._some.get(which)
            if plan is None:
                plan = self._some[which] = [None, self._set_plan(list(which))]
            if plan[0] == values:
                return
            self._last_in = None
            self._set(plan[1], values)
            plan[0] = values
            return
        if values == self._last_in:
            return
        for plan in self._some.values():
            plan[0] = None
        self._set(self._in_groups, values)
        self._last_in = values

    def _set(self, plan, values):
        gs, names, partial, arrays = plan
        for g in gs:
            if partial:
                g.fill(self._arrays)
            status = g.set(values)
            if status or self.errors:
                self._status(f"set{g.base}", status)
        if arrays:
            self._remember(names, values)

    def _read(self, gs, n):
        if len(gs) == 1 and gs[0].plain and gs[0].base == "Float64":
            g = gs[0]
            status = g.get()
            if status or self.errors:
                self._status("output evaluation", status)
            return g.values()
        out = [None] * n
        for g in gs:
            status = g.get()
            if status or self.errors:
                self._status(f"get{g.base}", status)
            for p, x in zip(g.positions, g.values()):
                out[p] = x
        return out

    def get_outputs(self):
        return self._read(self._out_groups, self._n_out) if self._n_out else []

    def get_state_outputs(self):
        return self._read(self._st_groups, self._n_state)

    def get_range(self, a: int, b: int):
        plan = self._ranges.get((a, b))
        if plan is None:
            plan = self._ranges[(a, b)] = groups3(self.fmu.dll, self._comp, "Get",
                                                  [self.variables[n] for n in self.outputs[a:b]], self._proto)
        return self._read(plan, b - a)

    def get_extra(self, names):
        self._live()
        key = tuple(names)
        plan = self._extra_plans.get(key)
        if plan is None:
            plan = self._extra_plans[key] = groups3(self.fmu.dll, self._comp, "Get",
                                                    [self.variables[n] for n in names], self._proto)
        return self._read(plan, len(names))

    def step(self, t, h):
        self.t = t
        flags = self._flags
        status = self._raw_do(self._comp, t, h, True, *self._do_flags)
        if status or self.errors or flags[0] or flags[1] or flags[2]:
            self.step_failed(status, t, h)
        self.t = t + h

    def step_failed(self, status, t, h):
        """After a step from t that answered ``status``, logged an error or set a flag of
        fmi3DoStep (also what the C loop calls then): what it means, as FMI 3.0 says."""
        flags = self._flags
        if status == 2:  # fmi3Discard: a request to terminate, or a step the FMU could not complete
            if self.errors and self._slave_failed():
                self._check("doStep")
            if flags[1]:
                self._terminated(t, h)
            self._check("doStep")
            raise ComponentError(self.name, t, f"doStep returned fmi3Discard at t={self._last.value:g}: the FMU "
                                               f"could not complete the step of {h:g} s (this master does not "
                                               f"repeat a step with a smaller size)")
        if status or self.errors:
            self._status("doStep", status)
        if flags[1]:  # terminateSimulation
            self._terminated(t, h)
        if flags[2]:
            raise ComponentError(self.name, t, f"doStep returned early at t={self._last.value:g} (early return "
                                               f"was not allowed at instantiation)")
        if flags[0] and self._event_mode:  # eventHandlingNeeded
            self.t = t + h
            self._event(t + h)

    def _terminated(self, t, h):
        when = self._last.value
        if not t <= when <= t + h:
            when = t + h
        self.errors.clear()
        self.t = when
        raise TerminationRequested(self.name, when)

    def _event(self, t):
        try:
            self.fmu.enterEventMode()
            self._update_discrete_states(t)
            self.fmu.enterStepMode()
        except (ComponentError, TerminationRequested):
            raise
        except Exception as exc:
            self._fail(f"event handling at t={t:g}", exc)

    def _update_discrete_states(self, t):
        for _ in range(MAX_EVENT_ITERATIONS):
            need, terminate, *_ = self.fmu.updateDiscreteStates()
            if terminate:
                self.errors.clear()
                self.t = t
                raise TerminationRequested(self.name, t)
            if not need:
                return
        raise ComponentError(self.name, t, f"the event at t={t:g} did not settle in {MAX_EVENT_ITERATIONS} "
                                           f"fmi3UpdateDiscreteStates calls")

    def fast_io(self):
        """The C loop's view (:mod:`.fastloop`) of an FMU whose inputs and outputs are all
        scalar Float64 (this project's); None otherwise (the Python loop runs)."""
        if self.fmu is None or any(v.base != "Float64" or v.array for v in (
                *(self.variables[n] for n in self.inputs), *(self.variables[n] for n in self.outputs))):
            return None
        return self._fast_io(("fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep"), fmi3=1,
                             flags=ctypes.addressof(self._flags), last=ctypes.addressof(self._last))
