"""Run a scenario end to end: system, components, co-simulation, results on disk."""

from __future__ import annotations

import json
import logging
import os
import platform
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from .analysis import default_record, summarize
from .component import LocalFMU
from .errors import FormationError, ScenarioError
from .formation import formation_system, robot_names, tree_parents
from .master import Master, Result
from .report import figures
from .scenario import Scenario
from .ssp import read_ssp

logger = logging.getLogger(__name__)

# transport name -> (module, class) of its remote component, imported on first use
TRANSPORTS: dict = {"zenoh": ("bridges.zenoh_bridge", "ZenohRemote"), "can": ("bridges.can_bridge", "can_component")}


def fmu_cache_dir() -> Path:
    from fmus.build import core_hash

    base = Path(os.environ.get("FORMATION_FMU_CACHE", Path.home() / ".cache" / "formation-cosim" / "fmus"))
    return base / core_hash()


def ensure_fmus(fmu_dir=None) -> Path:
    """The folder with this version's FMUs, built on first use."""
    from fmus.build import MODELS, build_fmus

    d = Path(fmu_dir) if fmu_dir else fmu_cache_dir()
    if not all((d / f"{m}.fmu").is_file() for m in MODELS):
        logger.info("building FMUs into %s", d)
        build_fmus(d)
    return d


def scenario_system(sc: Scenario, fmu_dir):
    """The scenario's system with its attacks, thresholds and mitigation applied."""
    if sc.system is not None:
        system, experiment = read_ssp(sc.system)
    else:
        f = sc.formation
        parents = tree_parents(f["robots"], f["topology"], f.get("branching", 2))
        system = formation_system(parents, fmu_dir, name=sc.name, accel_source=f.get("accel_source", "true"))
        experiment = {}
    robots = system.annotations.get("robots") or [n[:-6] for n in system.components if n.endswith(".plant")]
    for a in sc.attacks:
        comp = f"{a.robot}.attacker"
        if comp not in system.components:
            raise ScenarioError(f"{sc.path}: [[attack]] robot '{a.robot}' has no attacker in the system "
                                f"(robots: {', '.join(robots)})")
        system.components[comp].parameters.update(a.parameters())
    for comp, spec in sc.remote.items():
        if comp not in system.components:
            raise ScenarioError(f'{sc.path}: [remote."{comp}"]: no component named {comp!r} in the system')
        system.components[comp].remote = {**(system.components[comp].remote or {}), **spec}
    for r in robots:
        ctrl, aux = f"{r}.ctrl", f"{r}.aux"
        if ctrl in system.components:
            system.components[ctrl].parameters.update({
                "detector.threshold": sc.detector["threshold"], "detector.arm_time": sc.detector["arm_time"],
                "mitigation.enable": sc.mitigation["enable"], "mitigation.delay": sc.mitigation["delay"]})
        if aux in system.components:
            system.components[aux].parameters.update({
                "aux.threshold": sc.aux_detector["threshold"], "aux.arm_time": sc.aux_detector["arm_time"]})
    return system, experiment


def component_plan(sc: Scenario, fmu_dir, name: str):
    """(parameters, inputs, outputs) of one component as the master will run it: what a
    server needs to host it with the same configuration and signal layout."""
    fmu_dir = ensure_fmus(fmu_dir)
    system, _ = scenario_system(sc, fmu_dir)
    if name not in system.components:
        raise ScenarioError(f"{sc.path}: no component named {name!r} (components: {', '.join(system.components)})")
    comps = {n: LocalFMU(n, s.source) for n, s in system.components.items()}
    record = "all" if sc.run["record"] == "all" else default_record(system)
    plan = Master(system, comps, step=sc.run["step"], start=sc.run["start"], stop=sc.run["stop"],
                  ordering=sc.run["ordering"], record=record, record_interval=sc.run["record_interval"])
    return dict(system.components[name].parameters), list(plan.inputs[name]), list(plan.outputs[name])


def make_components(system) -> dict:
    """A component per system element: a local FMU, or the remote named by its ``remote`` spec."""
    import importlib

    comps = {}
    can_index = 0
    try:
        for name, spec in system.components.items():
            if spec.remote and spec.remote.get("transport") == "can" and spec.remote.get("device") != "odrive":
                # several CAN components get non-overlapping id blocks unless told otherwise
                spec.remote.setdefault("base_id", hex(0x100 + 0x80 * can_index))
                can_index += 1
            if spec.remote:
                transport = spec.remote.get("transport")
                if transport not in TRANSPORTS:
                    raise ScenarioError(f"component '{name}': unknown remote transport {transport!r} "
                                        f"(available: {', '.join(TRANSPORTS)})")
                module, cls = TRANSPORTS[transport]
                comps[name] = getattr(importlib.import_module(module), cls)(name, spec, system.name)
            else:
                comps[name] = LocalFMU(name, spec.source)
    except BaseException:
        for c in comps.values():
            c.terminate()
        raise
    return comps


def _versions() -> dict:
    out = {"python": platform.python_version()}
    for pkg in ("formation-cosim", "fmpy", "pythonfmu", "numpy"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    from fmus.build import core_hash

    out["fmu_core"] = core_hash()
    return out


def write_results(res: Result, out_dir: Path, meta: dict) -> None:
    """results.csv (time + <component>.<variable>) and metadata.json; called on success and failure."""
    out_dir.mkdir(parents=True, exist_ok=True)
    np.savetxt(out_dir / "results.csv", res.data, delimiter=",", header=",".join(res.columns), comments="",
               fmt="%.17g")  # exact: a run and its replay compare bit for bit from disk
    (out_dir / "metadata.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")


@dataclass
class Outcome:
    scenario: Scenario
    summary: dict
    result: Result
    figures: list
    out_dir: Path


def run_scenario(sc: Scenario, out_dir, fmu_dir=None, progress=None, make_figures=True,
                 components=None) -> Outcome:
    """Run one scenario; results (up to a failure) are on disk before any error is raised."""
    fmu_dir = ensure_fmus(fmu_dir)
    system, experiment = scenario_system(sc, fmu_dir)
    run = sc.run
    comps = components or make_components(system)
    record = "all" if run["record"] == "all" else default_record(system)
    master = Master(system, comps, step=run["step"], start=run["start"], stop=run["stop"],
                    ordering=run["ordering"], record=record, record_interval=run["record_interval"],
                    realtime=run.get("realtime"))
    out_dir = Path(out_dir)
    meta = {"scenario": sc.name, "scenario_file": str(sc.path) if sc.path else None,
            "scenario_text": sc.path.read_text() if sc.path else None, "versions": _versions(),
            "step": run["step"], "start": run["start"], "stop": run["stop"], "ordering": run["ordering"],
            "record_interval": run["record_interval"], "seed": "nn.seed parameter of each controller (default 1)",
            "parameters": {n: s.parameters for n, s in system.components.items()},
            "sources": {n: s.source for n, s in system.components.items()}, "experiment_in_system": experiment}
    try:
        master.setup()
        res = master.run(progress)
    finally:
        master.terminate()
    meta["status"] = "ok" if res.error is None else "error"
    meta["error"] = None if res.error is None else str(res.error)
    meta["wall_time_s"] = res.wall_time
    meta["stats"] = res.stats
    write_results(res, out_dir, meta)
    summary = None
    figs = []
    if len(res.time) > 1:
        summary = summarize(res, system, sc)
        summary["compare"] = sc.compare
        summary["stats"] = res.stats
        (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        if make_figures:
            figs = figures(res, system, sc, out_dir / "figures")
    if res.error is not None:
        raise res.error
    return Outcome(sc, summary, res, figs, out_dir)


__all__ = ["run_scenario", "scenario_system", "ensure_fmus", "make_components", "TRANSPORTS", "FormationError",
           "robot_names"]
