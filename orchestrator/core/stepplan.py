"""The plan of a Jacobi step, made once per master: which outputs are read where (state-only
ones after the step or with the first stage, feedthrough ones by stage ranges), which inputs
each stage and the step set, and which remote components evaluate and step in one exchange
(and may step after answering). The master calls it from :meth:`Master._plan_reads`."""

from __future__ import annotations


def plan_reads(m, outputs):
    """Which staged components read their outputs in parts (``_split``: per component
    (n_state, n_other), or None for every output in one read), which remote ones evaluate and
    step in one exchange (``_fused``) and may step after answering (``_deferred``); then the
    step's reads and writes (:func:`plan_jacobi_io`)."""
    staged = set(m.stages)
    m._split = [None] * len(m.names)
    for ci, n in enumerate(m.names):
        n_state = sum(1 for v in outputs[n] if m.variables[n][v].depends == ())
        if ci in staged and m.caps[ci].split_reads and \
                all(m.variables[n][v].type == "Real" for v in outputs[n]):
            m._split[ci] = (n_state, len(outputs[n]) - n_state)
    # a remote component whose inputs are all final at its only stage evaluates and steps
    # in one exchange there (eval_step: one round trip per step instead of two)
    m._fused = [False] * len(m.names)
    m._deferred = set()  # fused, and the outputs after its step come with its next exchange
    for ci, n in enumerate(m.names):
        comp = m.comps[ci]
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
                m._deferred.add(ci)
            elif m.caps[ci].undefer:  # it can answer with the outputs after the step too
                comp.undefer()
            else:
                ok = False
        m._fused[ci] = ok
    plan_jacobi_io(m)
    m._pending = [None] * len(m.names)
    for ci, n in enumerate(m.names):  # remote components bring recorded extras with a step
        if m.extra[n] and m.caps[ci].plan_extras:
            m.comps[ci].plan_extras(m.extra[n], m.rec_every)


def final_at(m, c, at: int, may_defer: bool = False) -> bool:
    """The source of connection c holds its value for this communication point before
    stage ``at``: a state-only output, an output of an unstaged component (read after the
    step) or a node computed in an earlier stage; the outputs of a deferred component (with
    ``may_defer``: of any that can defer its step) only after its stage."""
    src = c.src
    ci = m.names.index(src[0])
    deferred = ci in m.stages and m.caps[ci].deferred_step if may_defer else ci in m._deferred
    if deferred:  # its outputs of this point arrive at its stage (state-only ones too)
        return m.stages.index(ci) < at
    return (m.variables[src[0]][src[1]].depends == () or ci not in m.stages
            or m._node_stage.get(src, len(m.stages)) < at)


def plan_jacobi_io(m):
    """The reads and writes of a Jacobi step, each made once and no earlier than needed:

    - each stage of a component that reads its outputs apart reads the outputs that stage
      computes, no others (``_stage_io``: per stage, (component, "all" | "range" | None,
      first, end position));
    - a staged component's state-only outputs are read with its first stage's read (one
      call instead of one after the step and one at the stage) when nobody reads them
      before that stage (``_after_step``: "all", "state" or None);
    - a component whose inputs can be set apart (``split_reads``) gets at each stage the
      inputs that became final for it there, and in the step the ones final at none of its
      stages; any other component gets all its inputs at each of its stages and, unless
      they were all final at its last stage, in the step (``_step_sets``).

    ``_stage_io``: per stage (component, read, first, end, inputs to set: None for all,
    gather function); ``_step_io``: (component, inputs to set, gather function) for the
    components the step sets inputs of."""
    n = len(m.names)
    first = {ci: m.stages.index(ci) for ci in set(m.stages)}
    last = {ci: len(m.stages) - 1 - m.stages[::-1].index(ci) for ci in set(m.stages)}
    m._after_step = [None if m._fused[ci] else "all" if m._split[ci] is None else
                        "state" if m._split[ci][0] else None for ci in range(n)]
    deferred = set()
    for ci, sp in enumerate(m._split):
        if sp is None or not sp[0] or m._fused[ci]:
            continue
        name = m.names[ci]
        readers = {m.names.index(c.dst[0]) for c in m.system.connections
                   if c.src[0] == name and m.variables[name][c.src[1]].depends == ()}
        if all(cj != ci and first.get(cj, n + len(m.stages)) > first[ci] for cj in readers):
            deferred.add(ci)
            m._after_step[ci] = None
    m._stage_io = []
    for j, ci in enumerate(m.stages):
        sp, name = m._split[ci], m.names[ci]
        if sp is None:
            m._stage_io.append((ci, "all", 0, 0))
            continue
        mine = [p for p, v in enumerate(m.outputs[name]) if m._node_stage.get((name, v)) == j]
        a, b = (mine[0], mine[-1] + 1) if mine else (sp[0], sp[0])
        if ci in deferred and j == first[ci]:
            a = 0
        m._stage_io.append((ci, "range" if b > a else None, a, b))
    m._step_sets = [not (ci in last and all(final_at(m, c, last[ci]) for c in m.system.connections
                                               if c.dst[0] == m.names[ci])) for ci in range(n)]
    plan_inputs(m)


def plan_inputs(m):
    """Which inputs each stage and the step set (``_stage_io`` completed, ``_step_io``)."""
    n = len(m.names)
    apart = [m.caps[ci].split_reads for ci in range(n)]
    when = []  # per component and input: the first of its stages where the input is final
    for ci, name in enumerate(m.names):
        by_input = {c.dst[1]: c for c in m.system.connections if c.dst[0] == name}
        occ = [j for j, cj in enumerate(m.stages) if cj == ci]
        when.append([next((j for j in occ if final_at(m, by_input[v], j)), None) for v in m.inputs[name]])
    io = []
    for j, (ci, read, a, b) in enumerate(m._stage_io):
        if apart[ci]:
            sel = tuple(p for p, w in enumerate(when[ci]) if w == j)
            io.append((ci, read, a, b, sel, m._gather_fn(ci, sel)))
        else:
            io.append((ci, read, a, b, None, m._gather[ci]))
    m._stage_io = io
    m._step_io = []
    for ci in range(n):
        if m._fused[ci]:
            continue
        if apart[ci]:
            sel = tuple(p for p, w in enumerate(when[ci]) if w is None)
            if sel:
                m._step_io.append((ci, None if len(sel) == len(when[ci]) else sel,
                                      m._gather[ci] if len(sel) == len(when[ci]) else m._gather_fn(ci, sel)))
        elif m._step_sets[ci]:
            m._step_io.append((ci, None, m._gather[ci]))
