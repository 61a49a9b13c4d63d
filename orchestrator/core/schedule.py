"""The master's plan of a run, built once from a system and its components' declared
capabilities (:mod:`.protocol`) and frozen: the algorithm, apart from its execution (after
libcosim's algorithm/execution split). :class:`~.master.Master`, the partitioned master's
workers and :func:`~orchestrator.run.runner.component_plan` consume it; the master's loop only
executes it.

Every output value of a communication point lives in one flat list, the *value buffer*:
component ``ci``'s outputs (in the order of ``outputs[name]``) at ``offsets[ci]`` on, then,
after ``size``, the values read at recording instants only (``extra``). A gather (the values
of a component's inputs) and a recorded row are ``operator.itemgetter`` reads of that buffer;
a component's read is a slice assignment into it.

The step plan (Jacobi ordering):

- a component that reads its outputs apart (:class:`~.protocol.SplitReads`) reads at each
  stage the outputs that stage computes (``Stage.read`` ``RANGE``), its state-only outputs
  after the step (``after_step`` ``STATE``) or with its first stage when nobody reads them
  before; any other reads all its outputs at each stage and after the step (``ALL``);
- a component whose inputs can be set apart gets at each stage the inputs that became final
  for it there, and in the step the ones final at none of its stages; any other gets all its
  inputs at each of its stages and, unless they were all final at its last stage, in the step;
- a remote component whose inputs are all final at its only stage evaluates and steps in one
  exchange there (``fused``), and may answer before it steps (``deferred``).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, replace
from operator import itemgetter
from types import MappingProxyType
from typing import Callable, NamedTuple

from .errors import SystemDescriptionError
from .system import check, evaluation_plan, signal_flow_order


class Read(enum.Enum):
    """What a component's read at a stage or after the step fetches."""

    NONE = 0  # nothing
    ALL = 1  # every output (get_outputs)
    RANGE = 2  # the outputs at positions [a, b) (get_range)
    STATE = 3  # the state-only outputs, which come first (get_state_outputs)


class Route(NamedTuple):
    """Where an input's value comes from: a source component and its output position."""

    src: int
    pos: int


def getter(positions) -> Callable:
    """buffer -> the values at ``positions``, always a tuple (itemgetter of one is a value)."""
    positions = tuple(positions)
    if not positions:
        return lambda buf: ()
    if len(positions) == 1:
        (i,) = positions
        return lambda buf: (buf[i],)
    return itemgetter(*positions)


class Inputs(NamedTuple):
    """The inputs of component ``comp`` set at one place of the step: all of them (``which``
    None) or those at the input positions in ``which`` (empty: none)."""

    comp: int
    which: tuple | None
    gather: Callable  # value buffer -> the values, in the order of ``which``

    def apply(self, comps, buf) -> None:
        if self.which is None:
            comps[self.comp].set_inputs(self.gather(buf))
        elif self.which:
            comps[self.comp].set_inputs(self.gather(buf), self.which)


class Stage(NamedTuple):
    """One stage of the feedthrough resolution: set a component's inputs, then read."""

    comp: int
    read: Read
    a: int  # RANGE: the output positions [a, b)
    b: int
    inputs: Inputs


class Column(NamedTuple):
    """A recorded column: a position in the value buffer (an output or an extra)."""

    comp: int
    extra: bool
    pos: int  # position among the component's outputs or extras


@dataclass(frozen=True)
class Schedule:
    names: tuple  # component names, system order; a component's index is its place here
    ordering: str
    inputs: MappingProxyType  # name -> input names, in the order set_inputs takes them
    outputs: MappingProxyType  # name -> output names read every step, in get_outputs order
    extra: MappingProxyType  # name -> outputs read at recording instants only (get_extra)
    offsets: tuple  # per component, its outputs' first position in the value buffer
    extra_offsets: tuple  # per component, its extras' first position (after ``size``)
    size: int  # the outputs' values (extras follow)
    total: int  # outputs and extras
    routes: tuple  # per component, a Route per input
    stages: tuple  # the resolution's stages: component indices, in order
    node_stage: MappingProxyType  # (component, output) -> the stage that computes it
    split: tuple  # per component: (n_state, n_other) when it reads its outputs apart, else None
    fused: tuple  # per component: evaluates and steps in one exchange at its stage
    deferred: frozenset  # fused components whose outputs after the step come with their next exchange
    undefer: frozenset  # components that must answer with the outputs after the step
    after_step: tuple  # per component, a Read made after the step
    stage_io: tuple  # a Stage per resolution stage
    step_io: tuple  # the Inputs the step sets
    all_inputs: tuple  # per component, Inputs of every input (Gauss-Seidel, the first point)
    gs_order: tuple  # Gauss-Seidel: component indices in signal-flow order
    record: tuple  # recorded (component, output)
    rec: tuple  # a Column per recorded column
    column_types: tuple  # FMI type per column, "Real" for time first
    column_units: tuple
    rec_every: int

    @property
    def columns(self) -> list:
        return ["time"] + [f"{c}.{v}" for c, v in self.record]

    @property
    def row_extras(self) -> tuple:
        """The components with extras among the recorded columns."""
        return tuple(sorted({c.comp for c in self.rec if c.extra}))

    def port(self, comp: str, var: str) -> int:
        """The value buffer position of an output read every step."""
        ci = self.names.index(comp)
        return self.offsets[ci] + self.outputs[comp].index(var)

    def place(self, col: Column) -> int:
        base = self.extra_offsets if col.extra else self.offsets
        return base[col.comp] + col.pos

    def row_getter(self) -> Callable:
        return getter(self.place(c) for c in self.rec)

    def buffer(self) -> list:
        """A value buffer: the outputs, then the extras."""
        return [0.0] * self.total

    def keep(self, components) -> Schedule:
        """The schedule recording only the columns of ``components`` (a partition's)."""
        keep = [j for j, (c, _) in enumerate(self.record) if c in components]
        return replace(self, record=tuple(self.record[j] for j in keep), rec=tuple(self.rec[j] for j in keep),
                       column_types=("Real",) + tuple(self.column_types[j + 1] for j in keep),
                       column_units=("s",) + tuple(self.column_units[j + 1] for j in keep))


def build(system, variables: dict, caps: list, ordering: str = "jacobi", record="all", rec_every: int = 1,
          served=()) -> Schedule:
    """The schedule of ``system`` (``variables``: per component, its model description's
    variables; ``caps``: per component in system order, its :class:`~.protocol.Capabilities`;
    ``served``: components hosted elsewhere, whose recorded outputs cross with every step)."""
    check(system, variables)
    names = list(system.components)
    served = {n for n in names if system.components[n].remote} | set(served)
    inputs, outputs = _ports(system, variables, caps, names)
    record, extra = _plan_record(system, variables, caps, names, record, outputs, served)
    stage_names, node_stage = evaluation_plan(system, variables, names)
    for n in names:  # state-only outputs first, then by the stage computing them; vr order within
        var = variables[n]
        outputs[n].sort(key=lambda v, var=var, n=n: (var[v].depends != (), node_stage.get((n, v), -1), var[v].vr))
        inputs[n].sort(key=lambda v, var=var: var[v].vr)
    offsets, extra_offsets, n = [], [], 0
    for name in names:
        offsets.append(n)
        n += len(outputs[name])
    size = n
    for name in names:
        extra_offsets.append(n)
        n += len(extra[name])
    d = _Draft(system, variables, caps, names, inputs, outputs, node_stage, ordering, offsets)
    d.stages = [d.idx[n] for n in stage_names]
    from . import stepplan  # the step plan's algorithm (it builds this module's types)

    stepplan.plan(d)
    idx = d.idx
    rec = tuple(Column(idx[c], True, extra[c].index(v)) if v in extra[c] else Column(idx[c], False, outputs[c].index(v))
                for c, v in record)
    return Schedule(
        names=tuple(names), ordering=ordering, inputs=MappingProxyType({n: tuple(v) for n, v in inputs.items()}),
        outputs=MappingProxyType({n: tuple(v) for n, v in outputs.items()}),
        extra=MappingProxyType({n: tuple(v) for n, v in extra.items()}), offsets=tuple(offsets),
        extra_offsets=tuple(extra_offsets), size=size, total=n, routes=tuple(tuple(r) for r in d.routes),
        stages=tuple(d.stages), node_stage=MappingProxyType(dict(node_stage)), split=tuple(d.split),
        fused=tuple(d.fused), deferred=frozenset(d.deferred), undefer=frozenset(d.undefer),
        after_step=tuple(d.after_step), stage_io=tuple(d.stage_io), step_io=tuple(d.step_io),
        all_inputs=tuple(d.gather(ci) for ci in range(len(names))),
        gs_order=tuple(idx[n] for n in signal_flow_order(system, variables, names)) if ordering == "gauss-seidel"
        else tuple(range(len(names))),
        record=tuple(record), rec=rec,
        column_types=("Real",) + tuple(variables[c][v].type for c, v in record),
        column_units=("s",) + tuple(variables[c][v].unit for c, v in record), rec_every=rec_every)


def _ports(system, variables, caps, names):
    """Per component its connected inputs and outputs; a non-Real signal only between
    components that carry every type (``typed``)."""
    idx = {n: i for i, n in enumerate(names)}
    inputs = {n: [] for n in names}
    outputs = {n: [] for n in names}
    for c in system.connections:
        inputs[c.dst[0]].append(c.dst[1])
        if c.src[1] not in outputs[c.src[0]]:
            outputs[c.src[0]].append(c.src[1])
        for end, (comp, var) in (("from", c.src), ("to", c.dst)):
            vtype = variables[comp][var].type
            if vtype != "Real" and not caps[idx[comp]].typed:
                raise SystemDescriptionError(
                    f'connection "{c.src[0]}"."{c.src[1]}" -> "{c.dst[0]}"."{c.dst[1]}": {vtype} signal {end} '
                    f"'{comp}', which is served remotely: only Real signals cross a transport")
    return inputs, outputs


def _plan_record(system, variables, caps, names, record, outputs, served):
    """The recorded (component, output) list and, per component, the outputs read at
    recording instants only (``extra``); the others join ``outputs``."""
    extra = {n: [] for n in names}
    connected = {c.src for c in system.connections}
    if record == "all":
        record = [(n, v) for n in names for v, info in variables[n].items() if info.causality == "output"]
    record = [(n, v) for n, v in record]
    for comp, var in record:
        info = variables.get(comp, {}).get(var)
        if info is None or info.causality != "output":
            raise SystemDescriptionError(f"record: no output '{var}' in component '{comp}'")
        if var in outputs[comp] or var in extra[comp]:
            continue
        # an output no input reads is read at recording instants only by a component that
        # offers it (``lazy_outputs``: a local model then computes it only there); a served
        # component sends its recorded Real outputs with every step
        lazy = caps[names.index(comp)].lazy_outputs and comp not in served
        if info.type != "Real" or ((comp, var) not in connected and lazy):
            extra[comp].append(var)
        else:
            outputs[comp].append(var)
    return record, extra


class _Draft:
    """The schedule while it is planned (the builder's working state, never seen outside)."""

    def __init__(self, system, variables, caps, names, inputs, outputs, node_stage, ordering, offsets):
        self.system, self.variables, self.caps, self.names = system, variables, caps, names
        self.inputs, self.outputs, self.node_stage, self.ordering = inputs, outputs, node_stage, ordering
        self.offsets = offsets
        self.idx = {n: i for i, n in enumerate(names)}
        self.routes, self.transforms = [], []
        for n in names:
            r, x = [], []
            for j, inp in enumerate(inputs[n]):
                c = next(c for c in system.connections if c.dst == (n, inp))
                r.append(Route(self.idx[c.src[0]], outputs[c.src[0]].index(c.src[1])))
                if c.transform is not None:
                    x.append((j, c.transform))
            self.routes.append(r)
            self.transforms.append(x)
        self.undefer = set()

    def gather(self, ci, which=None) -> Inputs:
        """The Inputs of component ci at input positions ``which`` (None: all): an itemgetter
        over the value buffer, the connections' transformations applied to their values."""
        route = self.routes[ci]
        positions = range(len(route)) if which is None else which
        get = getter(self.offsets[route[j].src] + route[j].pos for j in positions)
        fns = dict(self.transforms[ci])
        used = tuple((k, fns[j]) for k, j in enumerate(positions) if j in fns)
        if not used:
            return Inputs(ci, which, lambda buf: list(get(buf)))

        def gather(buf):
            values = list(get(buf))
            for k, fn in used:
                values[k] = fn(values[k])
            return values
        return Inputs(ci, which, gather)
