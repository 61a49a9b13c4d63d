"""The master's plan of a run, frozen: built once by :func:`.planner.build` from a system and
its components' declared capabilities (:mod:`.protocol`), the algorithm apart from its
execution (after libcosim's algorithm/execution split). :class:`~.master.Master`, the
partitioned master's workers and :func:`~orchestrator.run.runner.component_plan` consume it;
the master's loop only executes it.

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
    positions: tuple = ()  # the values' places in the value buffer
    plain: bool = True  # no connection transforms a value (gather only reads)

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

    def span_of(self, ci: int, read: Read, a: int = 0, b: int = 0) -> tuple:
        """The value buffer positions [lo, hi) a read of component ``ci`` fills."""
        o = self.offsets[ci]
        if read is Read.RANGE:
            return o + a, o + b
        if read is Read.STATE:
            return o, o + self.split[ci][0]
        return (o, o + len(self.outputs[self.names[ci]])) if read is Read.ALL else (o, o)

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
