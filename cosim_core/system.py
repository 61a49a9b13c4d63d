"""A co-simulated system as data: components, connections, parameters.

Connections are pairs of (component, variable), never dotted strings (variable names hold
dots already). :func:`check` validates names, causality and types against the components'
model descriptions and finds algebraic loops over the direct-feedthrough dependencies.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .checks import did_you_mean
from .errors import AlgebraicLoopError, SystemDescriptionError
from .model import elements


@dataclass
class ComponentSpec:
    name: str
    source: str  # FMU path (resolved), or a model name resolved against a built FMU folder
    parameters: dict = field(default_factory=dict)
    remote: dict | None = None  # how to reach it when it is served elsewhere (bridges)


@dataclass(frozen=True)
class Linear:
    """``target = factor * source + offset`` (an SSP LinearTransformation, or a unit conversion)."""

    factor: float = 1.0
    offset: float = 0.0

    def __call__(self, value):
        return self.factor * value + self.offset


@dataclass(frozen=True)
class Mapping:
    """An SSP Boolean/Integer/EnumerationMappingTransformation: a table of source -> target
    values; a value the table does not list passes unchanged."""

    table: tuple  # ((source, target), ...)

    def __call__(self, value):
        for a, b in self.table:
            if a == value:
                return b
        return value


@dataclass(frozen=True)
class Connection:
    src: tuple  # (component, output variable)
    dst: tuple  # (component, input variable)
    transform: object = None  # None, Linear or Mapping: applied to the value on its way


@dataclass
class System:
    name: str
    components: dict  # name -> ComponentSpec (insertion order kept)
    connections: list  # [Connection]
    annotations: dict = field(default_factory=dict)

    def add(self, name, source, **parameters):
        if name in self.components:
            raise SystemDescriptionError(f"system '{self.name}': component '{name}' defined twice")
        self.components[name] = ComponentSpec(name, source, dict(parameters))
        return name

    def connect(self, src: tuple, dst: tuple, transform=None):
        self.connections.append(Connection(tuple(src), tuple(dst), transform))


def _family(v):
    """What a connection joins: the type family (an Enumeration is an Integer; an FMI 3.0
    Binary is apart from String, though both travel as text)."""
    return "Binary" if v.base == "Binary" else "Integer" if v.type == "Enumeration" else v.type


def expand_arrays(system: System, variables: dict) -> None:
    """Connections and parameters that name a whole FMI 3.0 array, made per element: an array
    output to an array input of the same size, an array parameter given a list of values."""
    conns = []
    for c in system.connections:
        (sc, sv), (dc, dv) = c.src, c.dst
        if sc not in variables or dc not in variables or (sv in variables[sc] and dv in variables[dc]):
            conns.append(c)
            continue
        a, b = elements(variables[sc], sv), elements(variables[dc], dv)
        if not a or not b or len(a) != len(b):
            if a and b:
                raise SystemDescriptionError(f'connection "{sc}"."{sv}" -> "{dc}"."{dv}": {len(a)} elements to '
                                             f"{len(b)} (an array connects to an array of its size)")
            conns.append(c)  # the check below names what is missing
            continue
        conns.extend(Connection((sc, x), (dc, y), c.transform) for x, y in zip(a, b))
    system.connections[:] = conns
    for name, spec in system.components.items():
        for p, value in list(spec.parameters.items()):
            if p in variables.get(name, {}) or not isinstance(value, list | tuple):
                continue
            names = elements(variables[name], p)
            if names and len(names) != len(value):
                raise SystemDescriptionError(f"component '{name}': parameter '{p}' has {len(names)} elements, "
                                             f"{len(value)} values given")
            if names:
                del spec.parameters[p]
                spec.parameters.update(zip(names, value))


def _names(variables, causality):
    return ", ".join(n for n, v in variables.items() if v.causality == causality)


def check(system: System, variables: dict) -> None:
    """Validate ``system`` against ``variables`` (component -> {name: VarInfo}); an error
    names the file the system was read from (``annotations["file"]``), if any."""
    try:
        _check(system, variables)
    except SystemDescriptionError as exc:
        origin = system.annotations.get("file")
        if origin and not str(exc).startswith(str(origin)):
            exc.args = (f"{origin}: {exc}", *exc.args[1:])
        raise


def _check(system: System, variables: dict) -> None:
    expand_arrays(system, variables)
    seen_dst = {}
    for c in system.connections:
        (sc, sv), (dc, dv) = c.src, c.dst
        where = f'connection "{sc}"."{sv}" -> "{dc}"."{dv}"'
        for comp in (sc, dc):
            if comp not in variables:
                raise SystemDescriptionError(f"{where}: no component named '{comp}' in system '{system.name}' "
                                             f"(components: {', '.join(variables)})")
        src = variables[sc].get(sv)
        if src is None or src.causality != "output":
            raise SystemDescriptionError(f"{where}: no output named '{sv}' in {sc} (outputs: "
                                         f"{_names(variables[sc], 'output')})")
        dst = variables[dc].get(dv)
        if dst is None or dst.causality != "input":
            raise SystemDescriptionError(f"{where}: no input named '{dv}' in {dc} (inputs: "
                                         f"{_names(variables[dc], 'input')})")
        if _family(src) != _family(dst):
            raise SystemDescriptionError(f"{where}: type mismatch, {src.base or src.type} output to "
                                         f"{dst.base or dst.type} input (a connection joins connectors of one "
                                         f"type; an Enumeration is an Integer, a Float32 a Real)")
        if isinstance(c.transform, Linear) and _family(src) != "Real":
            raise SystemDescriptionError(f"{where}: a linear transformation applies to Real connections only, "
                                         f"not {src.type}")
        if c.dst in seen_dst:
            raise SystemDescriptionError(f"{where}: input already driven by "
                                         f'"{seen_dst[c.dst][0]}"."{seen_dst[c.dst][1]}"')
        seen_dst[c.dst] = c.src
    for name, spec in system.components.items():
        for p in spec.parameters:
            v = variables[name].get(p)
            if v is None or not v.settable:
                what = "no parameter named" if v is None else f"'{p}' is a {v.causality} {v.variability} variable " \
                    f"that takes no value before initialisation; no parameter named"
                params = [n for n, x in variables[name].items() if x.causality == "parameter"]
                raise SystemDescriptionError(f"component '{name}': {what} '{p}'"
                                             f"{did_you_mean(p, params, 'parameters')}")
    find_algebraic_loop(system, variables)


def feedthrough(variables: dict, comp: str, out: str, inp: str) -> bool:
    deps = variables[comp][out].depends
    return deps is None or inp in deps


def find_algebraic_loop(system: System, variables: dict) -> None:
    """Raise :class:`AlgebraicLoopError` if outputs depend on themselves through connections."""
    # node = (component, output); edge a -> b when a drives an input of b's component that b
    # depends on directly
    by_dst_comp = {}
    for c in system.connections:
        by_dst_comp.setdefault(c.dst[0], []).append(c)
    graph = {}
    for comp, vs in variables.items():
        for out, v in vs.items():
            if v.causality != "output":
                continue
            for c in by_dst_comp.get(comp, []):
                if feedthrough(variables, comp, out, c.dst[1]):
                    graph.setdefault(c.src, []).append((comp, out))
    state = {}
    for start in list(graph):
        if state.get(start):
            continue
        stack = [(start, iter(graph.get(start, ())))]
        path = [start]
        state[start] = 1
        while stack:
            node, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                state[node] = 2
                stack.pop()
                path.pop()
            elif state.get(nxt) == 1:
                cyc = path[path.index(nxt):] + [nxt]
                raise AlgebraicLoopError("algebraic loop through direct feedthrough: " +
                                         " -> ".join(f'"{a}"."{b}"' for a, b in cyc))
            elif not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                stack.append((nxt, iter(graph.get(nxt, ()))))


def evaluation_plan(system: System, variables: dict, names: list) -> tuple[list, dict]:
    """Order in which to resolve direct-feedthrough outputs at a communication point.

    Nodes are the outputs that depend on inputs; a ordered by their dependencies over the
    connections (a variable-level topological order, so components may be visited more than
    once, as when a plant's acceleration depends on the attacker's torque which depends on the
    controller which reads the plant's separation). Consecutive nodes of one component form a
    stage: set that component's inputs, read its outputs. Returns the component names of the
    stages, in order, and per node (component, output) the index of the stage that computes
    it. Raises :class:`AlgebraicLoopError` on a cycle.
    """
    find_algebraic_loop(system, variables)
    nodes = [(n, o) for n in names for o, v in variables[n].items() if v.causality == "output" and v.depends != ()]
    node_set = set(nodes)
    by_dst_comp = {}
    for c in system.connections:
        by_dst_comp.setdefault(c.dst[0], []).append(c)
    preds = {nd: set() for nd in nodes}
    for comp, out in nodes:
        for c in by_dst_comp.get(comp, []):
            if c.src in node_set and feedthrough(variables, comp, out, c.dst[1]):
                preds[(comp, out)].add(c.src)
    succs = {nd: [] for nd in nodes}
    for nd, ps in preds.items():
        for p in ps:
            succs[p].append(nd)
    indeg = {nd: len(ps) for nd, ps in preds.items()}
    ready = [nd for nd in nodes if indeg[nd] == 0]
    left = {}  # component -> its nodes not scheduled yet
    for nd in nodes:
        left[nd[0]] = left.get(nd[0], 0) + 1
    stages, current, node_stage = [], None, {}
    while ready:
        # fewer stages (each one a round trip for a remote component): first a node of the
        # component being evaluated, then one of a component all of whose nodes are ready,
        # then one that other nodes wait for
        n_ready = {}
        for nd in ready:
            n_ready[nd[0]] = n_ready.get(nd[0], 0) + 1
        pick = next((nd for nd in ready if nd[0] == current), None)
        if pick is None:
            pick = next((nd for nd in ready if n_ready[nd[0]] == left[nd[0]]), None)
        if pick is None:  # a node others wait for; one nobody reads can wait for its component
            pick = next((nd for nd in ready if succs[nd]), ready[0])
        ready.remove(pick)
        left[pick[0]] -= 1
        if pick[0] != current:
            current = pick[0]
            stages.append(current)
        node_stage[pick] = len(stages) - 1
        for nx in succs[pick]:
            indeg[nx] -= 1
            if indeg[nx] == 0:
                ready.append(nx)
    return stages, node_stage


def signal_flow_order(system: System, variables: dict, names: list) -> list:
    """Component order for Gauss-Seidel: every component after the components that drive it,
    wherever the connections allow it. A feedback loop is opened at the component with the
    fewest outputs into the loop that depend directly on inputs from the loop (0: a state, such
    as a plant or an integrator), which then steps first on its inputs of the previous
    communication point; a component that feeds none of the loop waits for it; the declaration
    order decides among equals."""
    import heapq

    index = {n: i for i, n in enumerate(names)}
    outs = {n: [] for n in names}
    ins = {n: [] for n in names}
    for c in system.connections:
        if c.src[0] != c.dst[0]:
            outs[c.src[0]].append(c)
            ins[c.dst[0]].append(c)
    waiting = {n: len({c.src[0] for c in ins[n]}) for n in names}  # drivers not placed yet
    ready = [index[n] for n in names if waiting[n] == 0]
    heapq.heapify(ready)
    left, order = set(names), []

    def direct_into(n):  # outputs into the loop that depend on inputs driven from it
        driven = {c.dst[1] for c in ins[n] if c.src[0] in left}
        return sum(1 for c in outs[n] if c.dst[0] in left and (
            variables[n][c.src[1]].depends is None or driven.intersection(variables[n][c.src[1]].depends)))

    while left:
        while ready and names[ready[0]] not in left:
            heapq.heappop(ready)
        if ready:
            n = names[heapq.heappop(ready)]
        else:  # every component left waits for another: open a loop
            n = min(left, key=lambda m: (not any(c.dst[0] in left for c in outs[m]), direct_into(m), index[m]))
        order.append(n)
        left.discard(n)
        for d in {c.dst[0] for c in outs[n]}:
            waiting[d] -= 1
            if waiting[d] == 0 and d in left:
                heapq.heappush(ready, index[d])
    return order
