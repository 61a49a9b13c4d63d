"""What the application makes of a system, chosen once per system (:func:`profile_of`): the
*formation* profile for a formation of this project's FMUs (the cart and, per robot, plant,
controller, aux detector and attacker), the *generic* profile for any other system.

A profile supplies the parameters it sets from a scenario, what the master records, how
often, the summary, the figures and the one line a run reports. The runner asks the profile
and never asks again what kind of system it runs; the report reads the profile's name in each
summary.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from cosim_core import transports
from fmus.names import ATTACKER, AUX, CTRL, component
from orchestrator.report import analysis
from orchestrator.report import figures as report


@dataclass(frozen=True)
class Profile:
    name: str  # "formation" or "generic": written into summary.json as "profile"
    parameters: Callable  # (scenario, system) -> {component: {parameter: value}} the profile sets
    record: Callable  # (scenario, system) -> "all" or [(component, output)]
    every_point: bool  # records every communication point unless [run] record_interval is given
    summarize: Callable  # (result, system, scenario) -> summary dict
    figures: Callable  # (result, system, scenario, folder) -> [figure paths]
    headline: Callable  # (summary, result) -> the run's one line after "ok"

    def summary(self, res, system, scenario) -> dict:
        return {**self.summarize(res, system, scenario), "profile": self.name}


def _formation_parameters(sc, system) -> dict:
    """The scenario's detector, aux detector and mitigation settings, per robot."""
    out = {}
    for r in analysis.robots_of(system):
        out[component(r, CTRL)] = {
            "detector.threshold": sc.detector.threshold, "detector.arm_time": sc.detector.arm_time,
            "mitigation.enable": sc.mitigation.enable, "mitigation.delay": sc.mitigation.delay}
        out[component(r, AUX)] = {"aux.threshold": sc.aux_detector.threshold, "aux.arm_time": sc.aux_detector.arm_time}
    return out


def _formation_record(sc, system):
    """The formation's figures of merit (or ``[run] record = "all"``: every output)."""
    if sc.run.record == "all":
        return "all"
    rec = analysis.default_record(system)
    rec += analysis.residual_record(system) if sc.run.record == "detectors" else []
    # outputs a transport adds (the drives' feedback age, say): recorded where it serves a component
    for name, spec in system.components.items():
        kind = (spec.remote or {}).get("transport")
        if kind:  # checked when the scenario was read
            rec += [(name, v) for v in transports.get(kind, f"component '{name}'").outputs]
    # under a covert attack, what the robot believes: the sensors the attacker reports
    rec += [(component(a.robot, ATTACKER), f"sensor_out.{c}") for a in sc.attacks if a.type == "covert"
            for c in ("x", "y") if component(a.robot, ATTACKER) in system.components]
    return rec


def _alarms(summary, res) -> str:
    robots = summary["robots"].items()
    alarms = ", ".join(f"{r} {i['alarm_time']:.2f}" for r, i in robots if i["alarm_time"] is not None) or "none"
    aux = ", ".join(f"{r} {i['aux_alarm_time']:.2f}" for r, i in robots if i["aux_alarm_time"] is not None) or "none"
    return f"alarms: {alarms}; aux alarms: {aux}"


FORMATION = Profile("formation", _formation_parameters, _formation_record, False, analysis.summarize,
                    report.figures, _alarms)
GENERIC = Profile("generic", lambda sc, system: {}, lambda sc, system: "all", True, analysis.generic_summary,
                  report.system_figures, lambda summary, res: f"{len(res.columns) - 1} outputs recorded")
PROFILES = {p.name: p for p in (FORMATION, GENERIC)}


def profile_of(system) -> Profile:
    """The formation profile for a formation of this project's FMUs, else the generic one."""
    return FORMATION if analysis.is_formation(system) else GENERIC


def headline(summary: dict | None, res) -> str:
    """The one line of a run with its summary (a run too short to summarize has no robots)."""
    s = summary or {}
    return (FORMATION if "robots" in s else GENERIC).headline(s, res)
