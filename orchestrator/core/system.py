"""A co-simulated system as data: components, connections, parameters.

Connections are pairs of (component, variable), never dotted strings (variable names hold
dots already). :func:`check` validates names, causality and types against the components'
model descriptions and finds algebraic loops over the direct-feedthrough dependencies.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .errors import AlgebraicLoopError, SystemDescriptionError


@dataclass
class ComponentSpec:
    name: str
    source: str  # FMU path (resolved), or a model name resolved against a built FMU folder
    parameters: dict = field(default_factory=dict)
    remote: dict | None = None  # how to reach it when it is served elsewhere (bridges)


@dataclass(frozen=True)
class Connection:
    src: tuple  # (component, output variable)
    dst: tuple  # (component, input variable)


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

    def connect(self, src: tuple, dst: tuple):
        self.connections.append(Connection(tuple(src), tuple(dst)))


def _names(variables, causality):
    return ", ".join(n for n, v in variables.items() if v.causality == causality)


def check(system: System, variables: dict) -> None:
    """Validate ``system`` against ``variables`` (component -> {name: VarInfo})."""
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
        if src.type != dst.type:
            raise SystemDescriptionError(f"{where}: type mismatch, {src.type} output to {dst.type} input")
        if src.type != "Real":
            raise SystemDescriptionError(f"{where}: only Real connections are supported, got {src.type}")
        if c.dst in seen_dst:
            raise SystemDescriptionError(f"{where}: input already driven by "
                                         f'"{seen_dst[c.dst][0]}"."{seen_dst[c.dst][1]}"')
        seen_dst[c.dst] = c.src
    for name, spec in system.components.items():
        for p in spec.parameters:
            v = variables[name].get(p)
            if v is None or v.causality != "parameter":
                raise SystemDescriptionError(f"component '{name}': no parameter named '{p}' (parameters: "
                                             f"{_names(variables[name], 'parameter')})")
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


def evaluation_stages(system: System, variables: dict, names: list) -> list:
    """Order in which to resolve direct-feedthrough outputs at a communication point.

    Nodes are the outputs that depend on inputs; a ordered by their dependencies over the
    connections (a variable-level topological order, so components may be visited more than
    once, as when a plant's acceleration depends on the attacker's torque which depends on the
    controller which reads the plant's separation). Consecutive nodes of one component form a
    stage: set that component's inputs, read its outputs. Returns the component names of the
    stages, in order. Raises :class:`AlgebraicLoopError` on a cycle.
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
    stages, current = [], None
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
        for nx in succs[pick]:
            indeg[nx] -= 1
            if indeg[nx] == 0:
                ready.append(nx)
    return stages
