"""The planner: a system and its components' capabilities in, a frozen
:class:`~.schedule.Schedule` out (:func:`build`). It orders the ports, routes every input,
plans the feedthrough stages, decides which outputs are read where (state-only ones after the
step or with the first stage, feedthrough ones by stage ranges), which inputs each stage and
the step set, and which remote components evaluate and step in one exchange (and may step
after answering). Nothing here runs a component."""

from __future__ import annotations

from types import MappingProxyType

from .errors import SystemDescriptionError
from .schedule import Column, Inputs, Read, Route, Schedule, Stage, getter
from .system import check, evaluation_plan, signal_flow_order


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
    plan(d)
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
        places = tuple(self.offsets[route[j].src] + route[j].pos for j in positions)
        get = getter(places)
        fns = dict(self.transforms[ci])
        used = tuple((k, fns[j]) for k, j in enumerate(positions) if j in fns)
        if not used:
            return Inputs(ci, which, lambda buf: list(get(buf)), places)

        def gather(buf):
            values = list(get(buf))
            for k, fn in used:
                values[k] = fn(values[k])
            return values
        return Inputs(ci, which, gather, places, False)


def plan(m):
    """Which staged components read their outputs in parts (``split``: per component
    (n_state, n_other), or None for every output in one read), which remote ones evaluate and
    step in one exchange (``fused``) and may step after answering (``deferred``); then the
    step's reads and writes (:func:`plan_jacobi_io`)."""
    outputs = m.outputs
    staged = set(m.stages)
    m.split = [None] * len(m.names)
    for ci, n in enumerate(m.names):
        n_state = sum(1 for v in outputs[n] if m.variables[n][v].depends == ())
        if ci in staged and m.caps[ci].split_reads and \
                all(m.variables[n][v].type == "Real" for v in outputs[n]):
            m.split[ci] = (n_state, len(outputs[n]) - n_state)
    # a remote component whose inputs are all final at its only stage evaluates and steps
    # in one exchange there (eval_step: one round trip per step instead of two)
    m.fused = [False] * len(m.names)
    m.deferred = set()  # fused, and the outputs after its step come with its next exchange
    for ci, n in enumerate(m.names):
        if m.ordering != "jacobi" or not m.caps[ci].fusable or m.stages.count(ci) != 1:
            continue
        at = m.stages.index(ci)
        # every input final at the stage (a source that may defer its step counts as deferred:
        # the decisions do not depend on the order they are made in)
        ok = all(final_at(m, c, at, may_defer=True) for c in m.system.connections if c.dst[0] == n)
        if ok and m.caps[ci].deferred_step:
            # the outputs after the step arrive with the next exchange: nobody may read them
            # before this stage; a consumer that sets its inputs apart sets them at its first
            # stage after this one (or in the step), any other must be staged after it only
            consumers = {m.names.index(c.dst[0]) for c in m.system.connections if c.src[0] == n}
            allowed = all(m.caps[cj].split_reads or
                          all(p > at for p, s in enumerate(m.stages) if s == cj) for cj in consumers)
            if allowed:
                m.deferred.add(ci)
            elif m.caps[ci].undefer:  # it can answer with the outputs after the step too
                m.undefer.add(ci)
            else:
                ok = False
        m.fused[ci] = ok
    plan_jacobi_io(m)


def final_at(m, c, at: int, may_defer: bool = False) -> bool:
    """The source of connection c holds its value for this communication point before
    stage ``at``: a state-only output, an output of an unstaged component (read after the
    step) or a node computed in an earlier stage; the outputs of a deferred component (with
    ``may_defer``: of any that can defer its step) only after its stage."""
    src = c.src
    ci = m.names.index(src[0])
    deferred = ci in m.stages and m.caps[ci].deferred_step if may_defer else ci in m.deferred
    if deferred:  # its outputs of this point arrive at its stage (state-only ones too)
        return m.stages.index(ci) < at
    return (m.variables[src[0]][src[1]].depends == () or ci not in m.stages
            or m.node_stage.get(src, len(m.stages)) < at)


def plan_jacobi_io(m):
    """The reads and writes of a Jacobi step, each made once and no earlier than needed:

    - each stage of a component that reads its outputs apart reads the outputs that stage
      computes, no others (a :class:`~.schedule.Stage` per stage);
    - a staged component's state-only outputs are read with its first stage's read (one
      call instead of one after the step and one at the stage) when nobody reads them
      before that stage (``after_step``);
    - a component whose inputs can be set apart (``split_reads``) gets at each stage the
      inputs that became final for it there, and in the step the ones final at none of its
      stages; any other component gets all its inputs at each of its stages and, unless
      they were all final at its last stage, in the step.
    """
    n = len(m.names)
    first = {ci: m.stages.index(ci) for ci in set(m.stages)}
    last = {ci: len(m.stages) - 1 - m.stages[::-1].index(ci) for ci in set(m.stages)}
    m.after_step = [Read.NONE if m.fused[ci] else Read.ALL if m.split[ci] is None else
                    Read.STATE if m.split[ci][0] else Read.NONE for ci in range(n)]
    deferred = set()
    for ci, sp in enumerate(m.split):
        if sp is None or not sp[0] or m.fused[ci]:
            continue
        name = m.names[ci]
        readers = {m.names.index(c.dst[0]) for c in m.system.connections
                   if c.src[0] == name and m.variables[name][c.src[1]].depends == ()}
        if all(cj != ci and first.get(cj, n + len(m.stages)) > first[ci] for cj in readers):
            deferred.add(ci)
            m.after_step[ci] = Read.NONE
    reads = []
    for j, ci in enumerate(m.stages):
        sp, name = m.split[ci], m.names[ci]
        if sp is None:
            reads.append((ci, Read.ALL, 0, 0))
            continue
        mine = [p for p, v in enumerate(m.outputs[name]) if m.node_stage.get((name, v)) == j]
        a, b = (mine[0], mine[-1] + 1) if mine else (sp[0], sp[0])
        if ci in deferred and j == first[ci]:
            a = 0
        reads.append((ci, Read.RANGE if b > a else Read.NONE, a, b))
    step_sets = [not (ci in last and all(final_at(m, c, last[ci]) for c in m.system.connections
                                           if c.dst[0] == m.names[ci])) for ci in range(n)]
    plan_inputs(m, reads, step_sets)


def plan_inputs(m, reads, step_sets):
    """Which inputs each stage and the step set (``stage_io``, ``step_io``)."""
    n = len(m.names)
    apart = [m.caps[ci].split_reads for ci in range(n)]
    when = []  # per component and input: the first of its stages where the input is final
    for ci, name in enumerate(m.names):
        by_input = {c.dst[1]: c for c in m.system.connections if c.dst[0] == name}
        occ = [j for j, cj in enumerate(m.stages) if cj == ci]
        when.append([next((j for j in occ if final_at(m, by_input[v], j)), None) for v in m.inputs[name]])
    m.stage_io = []
    for j, (ci, read, a, b) in enumerate(reads):
        sel = tuple(p for p, w in enumerate(when[ci]) if w == j) if apart[ci] else None
        m.stage_io.append(Stage(ci, read, a, b, m.gather(ci, sel)))
    m.step_io = []
    for ci in range(n):
        if m.fused[ci]:
            continue
        if apart[ci]:
            sel = tuple(p for p, w in enumerate(when[ci]) if w is None)
            if sel:
                m.step_io.append(m.gather(ci, None if len(sel) == len(when[ci]) else sel))
        elif step_sets[ci]:
            m.step_io.append(m.gather(ci))
