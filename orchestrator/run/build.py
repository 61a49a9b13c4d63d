"""A scenario's system, built: this version's FMUs, the system with its attacks, noise,
remotes and the profile's parameters applied, its run window, its partitions for worker
processes, its components, and the plan of one component served elsewhere."""

from __future__ import annotations

import logging
import os
import threading
from pathlib import Path

from cosim_core import cbuild, checks, planner
from cosim_core.component import LocalFMU, describe_fmu
from cosim_core.errors import FormationError, ScenarioError
from cosim_core.master import Master, rec_every
from cosim_core.partition import PartitionedMaster
from cosim_core.protocol import capabilities, terminate_all
from cosim_core.ssp import read_ssp
from cosim_core.transports import parse_options
from fmus.names import ATTACKER, CART, CTRL, ROLES, component
from orchestrator.model.formation import formation_system, tree_parents
from orchestrator.model.scenario import Scenario
from orchestrator.report.analysis import leader_of, robots_of
from orchestrator.run.paths import RunFolder, place_files
from orchestrator.run.profile import profile_of

logger = logging.getLogger(__name__)


def fmu_cache_dir(fmi: int = 2) -> Path:
    from fmus.build import core_hash

    env = os.environ.get(cbuild.CACHE_ENV)
    return (Path(env) if env else cbuild.cache_dir("fmus")) / core_hash(fmi)


def ensure_fmus(fmu_dir=None, fmi: int = 2) -> Path:
    """The folder with this version's FMUs (FMI ``fmi``: 2 or 3), built on first use."""
    from fmus.build import MODELS, build_fmus

    d = Path(fmu_dir) if fmu_dir else fmu_cache_dir(fmi)
    if all((d / f"{m}.fmu").is_file() for m in MODELS):
        return d
    import fcntl

    d.parent.mkdir(parents=True, exist_ok=True)
    # one builder at a time per folder; the others wait, then find the FMUs built
    with open(d.parent / f".{d.name}.build-lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not all((d / f"{m}.fmu").is_file() for m in MODELS):
            logger.info("building FMI %d.0 FMUs into %s", fmi, d)
            build_fmus(d, fmi=fmi)
    return d


def scenario_system(sc: Scenario, fmu_dir, portable: bool | None = None):
    """The scenario's system with its attacks, thresholds and mitigation applied;
    ``portable`` (True/False) overrides the scenario's ``[formation] portable``."""
    system, experiment, _ = prepare(sc, fmu_dir, portable)
    return system, experiment


def prepare(sc: Scenario, fmu_dir, portable: bool | None = None):
    """(system, experiment, profile): the scenario's system, its DefaultExperiment, and the
    profile chosen for it once (:mod:`.profile`), whose parameters are applied."""
    if sc.system is not None:
        system, experiment = read_ssp(sc.system)
    else:
        f = sc.formation
        parents = tree_parents(f.robots, f.topology, f.branching)
        system = formation_system(parents, fmu_dir, name=sc.name, accel_source=f.accel_source,
                                  geometry=f.geometries(f"{sc.path}:"),
                                  portable=f.portable if portable is None else portable)
        experiment = {}
    robots = robots_of(system)
    for a in sc.attacks:
        comp = component(a.robot, ATTACKER)
        if comp not in system.components:
            raise ScenarioError(f"{sc.path}: [[attack]] robot '{a.robot}' has no attacker in the system "
                                f"(robots: {', '.join(robots)})")
        system.components[comp].parameters.update(a.parameters())
    known = set(robots)
    for r, _ in sc.noise.robots:
        if r not in known:
            raise ScenarioError(f"{sc.path}: [noise.{r}]: no robot named {r!r} (robots: {', '.join(robots)})")
    for stream, r in enumerate(robots if sc.noise.active else ()):
        if component(r, ATTACKER) in system.components:  # the noise is on the channels (the attacker FMU)
            system.components[component(r, ATTACKER)].parameters.update(
                {"noise.seed": sc.noise.seed, "noise.stream": stream,
                 **{f"noise.{c}": d for c, d in sc.noise.deviations(r).items()}})
    for comp, spec in sc.remote.items():
        if comp not in system.components:
            raise ScenarioError(f'{sc.path}: [remote."{comp}"]: no component named {comp!r} in the system')
        system.components[comp].remote = {**(system.components[comp].remote or {}), **spec}
    profile = profile_of(system)
    for comp, values in profile.parameters(sc, system).items():
        system.components[comp].parameters.update(values)
    for name, value in sc.overrides:
        comp = max((c for c in system.components if name.startswith(c + ".")), key=len, default=None)
        if comp is None and len(system.components) == 1:  # a single FMU: its variable names alone, as fmpy's
            comp = next(iter(system.components))
            name = f"{comp}.{name}"
        if comp is None:
            raise ScenarioError(f"--set {name}={value}: no component of {sc.name} starts {name!r} (components: "
                                f"{', '.join(system.components)})")
        system.components[comp].parameters[name[len(comp) + 1:]] = value
    if sc.system is None and sc.overrides:
        _check_geometry(sc, system)
    return system, experiment, profile


def _check_geometry(sc: Scenario, system) -> None:
    """The formation as its controllers' parameters place it, after [parameters] and --set:
    refused in one line if it stacks robots or cannot be held (formation_law.layout.check)."""
    from formation_law import layout
    from formation_law.params import FormationGeometry, RobotParams

    parents, names = system.annotations["parents"], system.annotations["robots"]
    geoms = []
    for r, p in zip(names, parents):
        params = system.components[component(r, CTRL)].parameters
        geoms.append(None if p < 0 else FormationGeometry(float(params["geom.L_d"]), float(params["geom.psi_d"])))
    try:
        layout.check(parents, geoms, RobotParams().d, names, sc.formation.min_spacing, sc.formation.max_amplification)
    except (ValueError, TypeError) as exc:
        raise ScenarioError(f"{sc.path}: [formation] with the parameters given ([parameters], --set): {exc}") from None


def run_window(sc: Scenario, system, experiment: dict, profile=None) -> dict:
    """start, stop and step of a run: the scenario's [run] where it sets them, else the
    system's DefaultExperiment, else (step) the smallest default step of its FMUs, else the
    [run] defaults."""
    every_point = (profile or profile_of(system)).every_point
    window = {"start": sc.run.start, "stop": sc.run.stop, "step": sc.run.step,
              # a formation: its figures' interval; any other system: every communication point
              "record_interval": sc.run.record_interval
              if not every_point or "record_interval" in sc.run_given else None}
    if sc.system is None:
        return window
    given = sc.run_given
    steps = []
    for spec in system.components.values():
        try:
            de = describe_fmu(spec.source)[0].defaultExperiment
        except FormationError:
            continue
        if de is not None and de.stepSize:
            steps.append(float(de.stepSize))
    found = {**({"step": min(steps)} if steps else {}), **experiment}
    for key in ("start", "stop", "step"):
        if key not in given and key in found:
            window[key] = found[key]
    where = f"{sc.path}: run window"
    if not window["stop"] > window["start"]:
        raise ScenarioError(f"{where}: needs stop > start (start={window['start']}, stop={window['stop']})")
    checks.number(window["step"], f"{where} step", checks.MIN_STEP, 10.0)
    if (window["stop"] - window["start"]) / window["step"] > checks.MAX_STEPS:
        raise ScenarioError(f"{where}: more than {checks.MAX_STEPS:g} communication steps")
    return window


def partitions(system, n: int) -> list:
    """``n`` groups of components for worker processes: whole robots in depth-first order of
    the formation tree (a subtree stays together: only its root waits for another process),
    the cart with the leader, other components one by one, cut into contiguous runs of about
    the same number of components."""
    units, seen = [], set()
    robots = robots_of(system)
    children = {}
    for r in robots:
        children.setdefault(leader_of(system, r), []).append(r)
    order, todo = [], list(reversed(children.get(None, [])))
    while todo:
        r = todo.pop()
        order.append(r)
        todo.extend(reversed(children.get(r, [])))
    order += [r for r in robots if r not in order]
    for r in order:
        unit = [c for c in system.components if c.startswith(f"{r}.") and c[len(r) + 1:] in ROLES]
        units.append(unit)
        seen.update(unit)
    if units and CART in system.components:
        units[0].insert(0, CART)
        seen.add(CART)
    units += [[c] for c in system.components if c not in seen]
    if n > len(units):
        raise ScenarioError(f"[run] processes = {n}: more than the {len(units)} robots or components to share")
    total, groups, acc = sum(len(u) for u in units), [[]], 0
    for u in units:
        if len(groups) < n and acc >= total * len(groups) / n and groups[-1]:
            groups.append([])
        groups[-1].extend(u)
        acc += len(u)
    return groups


def component_plan(sc: Scenario, fmu_dir, name: str):
    """(parameters, inputs, outputs) of one component as the master will run it: what a
    server needs to host it with the same configuration and signal layout (the run's
    schedule, planned with ``name`` served elsewhere)."""
    fmu_dir = ensure_fmus(fmu_dir) if sc.system is None else fmu_dir
    system, experiment, profile = prepare(sc, fmu_dir)
    if name not in system.components:
        raise ScenarioError(f"{sc.path}: no component named {name!r} (components: {', '.join(system.components)})")
    comps = [LocalFMU(n, s.source) for n, s in system.components.items()]
    run, win = sc.run, run_window(sc, system, experiment, profile)
    plan = planner.build(system, {c.name: c.variables for c in comps}, [capabilities(c) for c in comps],
                          run.ordering, profile.record(sc, system), rec_every(win["step"], win["record_interval"]),
                          served={name})
    return dict(system.components[name].parameters), list(plan.inputs[name]), list(plan.outputs[name])


def make_components(system) -> dict:
    """A component per system element: a local FMU, or the remote of the transport its
    ``remote`` table names (:mod:`.core.transports`)."""
    comps, used = {}, {}
    try:
        for name, spec in system.components.items():
            if spec.remote:
                transport, options = parse_options(spec.remote, f"component '{name}' remote")
                index = used[transport.name] = used.get(transport.name, -1) + 1
                comps[name] = transport.remote(name, spec, system.name, options, index)
            else:
                comps[name] = LocalFMU(name, spec.source)
    except BaseException:
        terminate_all(comps.values())
        raise
    return comps


def _master(system, components, processes: int, kw: dict):
    if processes > 1 and components is None:
        return PartitionedMaster(system, partitions(system, processes), **kw)
    comps = components or make_components(system)
    try:
        return Master(system, comps, **kw)
    except BaseException:
        terminate_all(comps.values())
        raise


class KeptMasters:
    """Masters whose FMU instances a process keeps between runs (a campaign worker): the next
    run of a system of the same shape (components, FMU files, connections, window, recording;
    parameters may differ) takes the master, its built schedule, and its instances, which
    are reset (fmi2Reset) rather than instantiated. One shape is kept: the last."""

    def __init__(self):
        self._lock, self._kept = threading.Lock(), {}

    @staticmethod
    def shape(system, kw: dict) -> str:
        def version(path):  # an FMU rebuilt in place is another FMU
            try:
                st = os.stat(path)
                return st.st_size, st.st_mtime_ns
            except OSError:
                return None
        return repr(([(n, c.source, version(c.source), c.remote) for n, c in system.components.items()],
                     [(c.src, c.dst, c.transform) for c in system.connections], sorted(kw.items())))

    def _swap(self, kept: dict, key: str | None = None):
        """Keep ``kept`` instead of what is kept; the master under ``key`` is returned, every
        other one's instances are freed."""
        with self._lock:
            old, self._kept = self._kept, kept
        master = old.pop(key, None) if key is not None else None
        terminate_all([c for m in old.values() for c in m.comps])
        return master

    def clear(self) -> None:
        """Free every kept instance (at the process's exit: before the extraction folders go)."""
        self._swap({})

    def take(self, key: str):
        return self._swap({}, key)

    def give(self, key: str, master) -> None:
        master.terminate(keep=True)
        self._swap({key: master})


def build_run(sc: Scenario, fmu_dir=None, portable: bool | None = None, components=None,
              kept: KeptMasters | None = None, files: RunFolder | None = None):
    """(system, experiment, profile, window, master) of one run: the FMUs built if needed, the
    system prepared, its window, the files its remotes write placed in ``files`` (the run's
    output folder; default the current directory, :mod:`.paths`), and its master
    (``components``: instances to run instead of the system's own; ``[run] processes`` > 1: a
    partitioned master). With ``kept``, a kept master of the same shape is taken
    (``master.shape`` says the key it goes back under)."""
    fmu_dir = ensure_fmus(fmu_dir) if sc.system is None else fmu_dir
    system, experiment, profile = prepare(sc, fmu_dir, portable)
    run, window = sc.run, run_window(sc, system, experiment, profile)
    place_files(sc, system, files)
    kw = dict(step_size=window["step"], start=window["start"], stop=window["stop"], ordering=run.ordering,
              record=profile.record(sc, system), record_interval=window["record_interval"], realtime=run.realtime)
    logger.info("%s: %d components, %d connections (%s profile); t = %g .. %g s, step %g s, %d process(es)", sc.name,
                len(system.components), len(system.connections), profile.name, window["start"], window["stop"],
                window["step"], run.processes)
    local = components is None and run.processes == 1 and not any(c.remote for c in system.components.values())
    if kept is None or not local:
        return system, experiment, profile, window, _master(system, components, run.processes, kw)
    key = KeptMasters.shape(system, kw)
    master = kept.take(key)
    if master is None:
        master = _master(system, None, 1, kw)
    master.system, master.shape = system, key  # the parameters of this run (setup reads them)
    return system, experiment, profile, window, master
