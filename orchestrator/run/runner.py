"""Run a scenario end to end: system, components, co-simulation, results on disk."""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim_core import checks, interrupt, planner
from cosim_core.component import LocalFMU, describe_fmu
from cosim_core.errors import FormationError, ResultsError, RunInterrupted, ScenarioError, SystemDescriptionError
from cosim_core.master import Master, Result, rec_every
from cosim_core.partition import PartitionedMaster
from cosim_core.protocol import capabilities, terminate_all
from cosim_core.results import (
    FiguresNotWritten,
    ResultsWriter,
    discard,
    figures_not_written,
    publish,
    staging_dir,
    write_json,
)
from cosim_core.ssp import read_ssp
from cosim_core.transports import parse_options
from fmus.names import ATTACKER, CART, ROLES, component
from orchestrator.model.formation import formation_system, robot_names, tree_parents
from orchestrator.model.scenario import Scenario
from orchestrator.report.analysis import leader_of, robots_of
from orchestrator.run.files import run_metadata
from orchestrator.run.files import write_parquet as _write_parquet
from orchestrator.run.profile import profile_of

logger = logging.getLogger(__name__)

def fmu_cache_dir() -> Path:
    from fmus.build import core_hash

    base = Path(os.environ.get("FORMATION_FMU_CACHE", Path.home() / ".cache" / "formation-cosim" / "fmus"))
    return base / core_hash()


def ensure_fmus(fmu_dir=None) -> Path:
    """The folder with this version's FMUs, built on first use."""
    from fmus.build import MODELS, build_fmus

    d = Path(fmu_dir) if fmu_dir else fmu_cache_dir()
    if all((d / f"{m}.fmu").is_file() for m in MODELS):
        return d
    import fcntl

    d.parent.mkdir(parents=True, exist_ok=True)
    # one builder at a time per folder; the others wait, then find the FMUs built
    with open(d.parent / f".{d.name}.build-lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not all((d / f"{m}.fmu").is_file() for m in MODELS):
            logger.info("building FMUs into %s", d)
            build_fmus(d)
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
        if comp is None:
            raise ScenarioError(f"--set {name}={value}: no component of {sc.name} starts {name!r} (components: "
                                f"{', '.join(system.components)})")
        system.components[comp].parameters[name[len(comp) + 1:]] = value
    return system, experiment, profile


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


@dataclass
class Outcome:
    """What a run left: its summary, results and figures in ``out_dir``, the system it ran,
    and the error that ended it (None: it ran to its stop time)."""

    scenario: Scenario
    summary: dict | None
    result: Result
    figures: list
    out_dir: Path
    system: object = None
    error: BaseException | None = None
    profile: object = None  # the profile chosen for the system (:mod:`.profile`)


def _records(res, system, profile, sc, meta, stage) -> dict:
    """metadata.json and summary.json of a run, into the staging folder. A Ctrl-C or SIGTERM
    while they are written waits until they are (then the command stops before the figures):
    what was computed is never left without its summary."""
    with interrupt.guard():
        summary = _write_records(res, system, profile, sc, meta, stage)
        got = interrupt.pending()
    if got is not None:
        raise RunInterrupted(f"stopped by {interrupt.describe(got)} after the run had finished (results and "
                             f"summary written, no figures)", got)
    return summary


def _figures(res, system, profile, sc, meta, summary, folder) -> list:
    """The figures of a published run, drawn into its folder (after the results are out)."""
    if len(res.time) <= 1:
        return []
    try:
        return profile.figures(res, system, sc, Path(folder) / "figures")
    except RunInterrupted as exc:  # an interrupt while drawing: the results are kept, the command stops
        exc.args = (f"{exc} while drawing the figures (the run had finished)",)
        raise
    except OSError as exc:  # a full disk: the results are kept, the scenario is not "ok"
        raise figures_not_written(exc, folder, meta, summary) from None
    except Exception as exc:  # results and summary are kept; the figures are not essential
        logger.warning("%s: figures failed (%s: %s)", sc.name, type(exc).__name__, exc)
        return []


def _write_records(res, system, profile, sc, meta, stage) -> dict:
    meta["status"] = "ok" if res.error is None else "interrupted" if isinstance(
        res.error, RunInterrupted) else "error"
    meta["error"] = None if res.error is None else str(res.error)
    meta["wall_time_s"] = res.wall_time
    meta["stats"] = res.stats
    meta["units"] = dict(zip(res.columns, res.units)) if res.units else {}
    if sc.run.format == "parquet":
        _write_parquet(res, stage / "results.parquet")
        (stage / "results.csv").unlink()  # the CSV was the journal while running
    write_json(stage / "metadata.json", meta)
    if len(res.time) <= 1:  # nothing to summarize but the outcome (the report still lists it)
        summary = {"scenario": sc.name, "title": sc.title, "status": meta["status"], "error": meta["error"],
                   "simulated_until": float(res.time[-1]) if len(res.time) else None}
    else:
        summary = profile.summary(res, system, sc)
        summary["status"] = meta["status"]
        summary["compare"] = sc.compare
        summary["stats"] = res.stats
    write_json(stage / "summary.json", summary)
    return summary


def _read_summary(out_dir):
    try:
        return json.loads((Path(out_dir) / "summary.json").read_text())
    except (OSError, ValueError):
        return None


def _master(system, components, processes: int, kw: dict):
    if processes > 1 and components is None:
        return PartitionedMaster(system, partitions(system, processes), **kw)
    comps = components or make_components(system)
    try:
        return Master(system, comps, **kw)
    except BaseException:
        terminate_all(comps.values())
        raise


def _run_into(master, stage: Path, progress) -> Result:
    """Set up, run with the rows written into ``stage/results.csv`` as they come, terminate."""
    writer = ResultsWriter(stage / "results.csv", master.columns, master.column_types)
    try:
        try:
            master.setup()
            return master.run(progress, sink=writer)
        except (SystemDescriptionError, ScenarioError):
            raise  # bad input (an FMU that does not load, a parameter it lacks): not a run
        except FormationError as exc:  # failed or stopped during setup: nothing computed
            return Result(master.columns, np.zeros((0, len(master.columns))), exc)
    finally:
        try:
            writer.close()  # the results first: a terminate may wait on a link that is gone
        finally:
            master.terminate()


def run(sc: Scenario, out_dir, fmu_dir=None, progress=None, make_figures=True,
        components=None, portable: bool | None = None) -> Outcome:
    """Run one scenario into ``out_dir`` (replaced whole, see :mod:`.results`). A failure or
    an interrupt of the run is the returned :class:`Outcome`'s ``error``, with what was
    computed up to then on disk; bad input (a scenario, an FMU or a folder that cannot be used)
    raises."""
    if sc.run.format == "parquet":
        import importlib.util

        if importlib.util.find_spec("pyarrow") is None:
            raise ScenarioError(f"{sc.name}: results as Parquet need pyarrow: pip install 'formation-cosim[campaign]'")
    fmu_dir = ensure_fmus(fmu_dir) if sc.system is None else fmu_dir
    system, experiment, profile = prepare(sc, fmu_dir, portable)
    run, window = sc.run, run_window(sc, system, experiment, profile)
    out_dir = Path(out_dir)
    kw = dict(step_size=window["step"], start=window["start"], stop=window["stop"], ordering=run.ordering,
              record=profile.record(sc, system), record_interval=window["record_interval"], realtime=run.realtime)
    master = _master(system, components, run.processes, kw)
    meta = run_metadata(sc, system, experiment, window)
    stage = staging_dir(out_dir)
    try:
        res = _run_into(master, stage, progress)
        if isinstance(res.error, ResultsError):
            raise res.error
        try:
            summary = _records(res, system, profile, sc, meta, stage)
        except RunInterrupted as exc:  # the results and summary are complete
            publish(stage, out_dir)
            return Outcome(sc, _read_summary(out_dir), res, [], out_dir, system, exc, profile)
        publish(stage, out_dir)
    except ResultsError as exc:  # named for the user's folder, never the staging folder
        discard(stage)
        exc.args = tuple(str(a).replace(str(stage), str(out_dir)) for a in exc.args) or exc.args
        raise
    except BaseException:
        discard(stage)
        raise
    try:  # the results are published: the figures go into the published folder
        figs = _figures(res, system, profile, sc, meta, summary, out_dir) if make_figures else []
    except RunInterrupted as exc:
        return Outcome(sc, summary, res, [], out_dir, system, exc, profile)
    except FiguresNotWritten as exc:  # the results are kept, with status "error"
        error = ResultsError(f"{out_dir}: {exc}")
        return Outcome(sc, _read_summary(out_dir), res, [], out_dir, system, error, profile)
    return Outcome(sc, summary, res, figs, out_dir, system, res.error, profile)


def run_scenario(*args, **kw) -> Outcome:
    """:func:`run`, raising the error that ended the run (what was computed is on disk)."""
    outcome = run(*args, **kw)
    if outcome.error is not None:
        raise outcome.error
    return outcome


__all__ = ["run", "run_scenario", "Outcome", "scenario_system", "ensure_fmus", "make_components", "FormationError",
           "robot_names"]
