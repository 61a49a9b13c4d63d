"""The step plan's algorithm (:mod:`.schedule` describes the plan): which outputs are read
where (state-only ones after the step or with the first stage, feedthrough ones by stage
ranges), which inputs each stage and the step set, and which remote components evaluate and
step in one exchange (and may step after answering). It fills the schedule's draft ``m``."""

from __future__ import annotations

from .schedule import Read, Stage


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
