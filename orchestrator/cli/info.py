"""``formation info``: what an FMU, a system file or a scenario holds, before running it: its
variables, its parameters with the values they will get, and its default experiment (the run
window ``formation run`` takes)."""

from __future__ import annotations

import json
from pathlib import Path

from cosim_core.component import describe_fmu

CAUSALITIES = ("parameter", "calculatedParameter", "input", "output", "local", "independent")


def fmu_info(path) -> dict:
    """The model description of one FMU, as a dict (what ``--json`` prints)."""
    md, variables = describe_fmu(path)
    de = md.defaultExperiment
    cs = md.coSimulation
    return {
        "file": str(path), "model": md.modelName, "fmi_version": md.fmiVersion,
        "co_simulation": cs.modelIdentifier if cs is not None else None,
        "generation_tool": md.generationTool, "description": md.description,
        "default_experiment": None if de is None else {k: _num(getattr(de, a, None)) for k, a in
                                                       (("start", "startTime"), ("stop", "stopTime"),
                                                        ("step", "stepSize"), ("tolerance", "tolerance"))},
        "variables": [{"name": v.name, "causality": v.causality, "type": v.type, "unit": v.unit, "start": v.start,
                       "description": v.description} for v in variables.values()],
    }


def _num(x):
    try:
        return None if x in (None, "") else float(x)
    except (TypeError, ValueError):
        return None


def system_info(sc, fmu_dir) -> dict:
    """A scenario's system (or a system file's): its components, each with its FMU and the
    parameters the system sets, the connections, and the run window."""
    from orchestrator.run.build import prepare, run_window

    system, experiment, profile = prepare(sc, fmu_dir)
    window = run_window(sc, system, experiment, profile)
    comps = {}
    for name, spec in system.components.items():
        entry = {"fmu": str(spec.source), "parameters": dict(spec.parameters)}
        if spec.remote:
            entry["remote"] = dict(spec.remote)
        comps[name] = entry
    return {"scenario": sc.name, "title": sc.title, "system": system.name, "profile": profile.name,
            "run": {k: window[k] for k in ("start", "stop", "step", "record_interval")},
            "components": comps, "connections": len(system.connections)}


def cmd_info(args) -> int:
    from orchestrator.model.scenario import load_scenario, resolve
    from orchestrator.run.build import ensure_fmus

    p = resolve(args.file)
    if p.suffix.lower() == ".fmu":
        info = fmu_info(p)
        print(json.dumps(info, indent=2, default=str) if args.json else _fmu_text(info, args.all))
        return 0
    sc = load_scenario(p)
    info = system_info(sc, ensure_fmus(args.fmus) if sc.system is None else None)
    print(json.dumps(info, indent=2, default=str) if args.json else _system_text(info))
    return 0


def _fmu_text(info, show_all: bool) -> str:
    de = info["default_experiment"] or {}
    lines = [f"{info['model']}: FMI {info['fmi_version']} co-simulation FMU ({Path(info['file']).name}"
             + (f", made by {info['generation_tool']}" if info["generation_tool"] else "") + ")"]
    if info["description"]:
        lines.append(info["description"])
    lines.append("default experiment: " + (", ".join(f"{k} {v:g}" for k, v in de.items() if v is not None) or "none"))
    for caus in CAUSALITIES:
        vs = [v for v in info["variables"] if v["causality"] == caus]
        if not vs or (caus == "local" and not show_all):
            continue
        lines.append(f"{caus} ({len(vs)}):")
        for v in vs:
            start = "" if v["start"] is None else f" = {v['start']}"
            unit = f" [{v['unit']}]" if v["unit"] else ""
            desc = f"  {v['description']}" if v["description"] else ""
            lines.append(f"  {v['name']}{start}{unit} ({v['type']}){desc}")
    hidden = sum(1 for v in info["variables"] if v["causality"] == "local")
    if hidden and not show_all:
        lines.append(f"({hidden} local variables: --all lists them)")
    return "\n".join(lines)


def _system_text(info) -> str:
    r = info["run"]
    lines = [f"{info['scenario']}: {info['title'] or info['system']} ({info['profile']} profile)",
             f"run: start {r['start']:g} s, stop {r['stop']:g} s, step {r['step']:g} s, "
             + (f"recorded every {r['record_interval']:g} s" if r["record_interval"] else "every step recorded"),
             f"{len(info['components'])} components, {info['connections']} connections:"]
    for name, c in info["components"].items():
        params = ", ".join(f"{k}={v}" for k, v in c["parameters"].items())
        where = f" served by {c['remote'].get('transport')}" if c.get("remote") else ""
        lines.append(f"  {name}: {Path(c['fmu']).name}{where}" + (f"; {params}" if params else ""))
    return "\n".join(lines)


def add_command(sub, fmus_help: str) -> None:
    i = sub.add_parser("info", help="what an FMU, a system file or a scenario holds: variables, parameters, "
                                    "default experiment")
    i.add_argument("file", help="an .fmu, an .ssp/.ssd system, or a scenario (a name or a .toml file)")
    i.add_argument("--fmus", help=fmus_help)
    i.add_argument("--all", action="store_true", help="an FMU's local variables too")
    i.set_defaults(func=cmd_info)
