"""Scenario files (TOML): which system, which attacks, mitigation, step, duration, thresholds.

See README.md ("Scenario files") for the schema; the shipped scenarios are in
``orchestrator/scenarios``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .errors import ScenarioError

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
FOREVER = 1e9  # the attacker FMU's "for ever" duration

_TOP = {"name", "title", "description", "formation", "system", "run", "detector", "aux_detector", "mitigation",
        "attack", "compare", "remote"}
REMOTE_TRANSPORTS = ("zenoh", "can")
_SECTIONS = {
    "formation": {"robots": int, "topology": str, "branching": int, "accel_source": str},
    "run": {"step": float, "start": float, "stop": float, "ordering": str, "record_interval": float,
            "record": str, "realtime": float},
    "detector": {"threshold": float, "arm_time": float},
    "aux_detector": {"threshold": float, "arm_time": float},
    "mitigation": {"enable": bool, "delay": float},
}
_ATTACK = {"robot": str, "type": str, "onset": float, "duration": float, "offset": list, "amplitude": list,
           "frequency": list, "phase": list, "sensor_onset": float, "sensor_duration": float}
ATTACK_TYPES = {"fdi": 1, "covert": 2}


@dataclass
class Attack:
    robot: str
    type: str
    onset: float
    duration: float = math.inf
    offset: tuple = (0.0, 0.0)
    amplitude: tuple = (0.0, 0.0)
    frequency: tuple = (0.0, 0.0)
    phase: tuple = (0.0, 0.0)
    sensor_onset: float | None = None
    sensor_duration: float = math.inf

    def parameters(self) -> dict:
        """Attacker FMU parameters."""
        def fin(x):
            return FOREVER if math.isinf(x) else float(x)
        p = {"attack.mode": ATTACK_TYPES[self.type], "attack.onset": float(self.onset),
             "attack.duration": fin(self.duration)}
        for key, pair in (("offset", self.offset), ("amp", self.amplitude), ("freq", self.frequency),
                          ("phase", self.phase)):
            p[f"attack.{key}_v"], p[f"attack.{key}_w"] = float(pair[0]), float(pair[1])
        if self.type == "covert":
            p["attack.sensor_onset"] = float(self.onset if self.sensor_onset is None else self.sensor_onset)
            p["attack.sensor_duration"] = fin(self.sensor_duration)
        return p


@dataclass
class Scenario:
    name: str
    path: Path | None
    title: str = ""
    description: str = ""
    formation: dict = field(default_factory=lambda: {"robots": 3, "topology": "right-wing", "branching": 2,
                                                     "accel_source": "true"})
    system: Path | None = None
    run: dict = field(default_factory=lambda: {"step": 0.01, "start": 0.0, "stop": 150.0, "ordering": "jacobi",
                                               "record_interval": 0.05, "record": "default"})
    detector: dict = field(default_factory=lambda: {"threshold": 0.01, "arm_time": 10.0})
    aux_detector: dict = field(default_factory=lambda: {"threshold": 0.005, "arm_time": 10.0})
    mitigation: dict = field(default_factory=lambda: {"enable": False, "delay": 5.0})
    attacks: list = field(default_factory=list)
    compare: dict = field(default_factory=dict)
    remote: dict = field(default_factory=dict)  # component -> how to reach it (bridges)

    @property
    def onset(self) -> float | None:
        return min((a.onset for a in self.attacks), default=None)


def _typed(value, want, where):
    if want is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if not isinstance(value, want) or (want is int and isinstance(value, bool)):
        raise ScenarioError(f"{where}: expected {want.__name__}, got {type(value).__name__} {value!r}")
    return value


def _pair(value, where):
    if not isinstance(value, list) or len(value) != 2 or not all(isinstance(v, int | float) for v in value):
        raise ScenarioError(f"{where}: expected a pair of numbers [v, w], got {value!r}")
    return (float(value[0]), float(value[1]))


def load_scenario(path) -> Scenario:
    """Parse and check a scenario file; every error names the file and the key."""
    path = Path(path)
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in SCENARIO_DIR.glob("*.toml")))
        raise ScenarioError(f"scenario file not found: {path} (shipped scenarios: {known})")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc})") from None
    unknown = set(data) - _TOP
    if unknown:
        raise ScenarioError(f"{path}: unknown key '{sorted(unknown)[0]}' (known: {', '.join(sorted(_TOP))})")
    sc = Scenario(name=_typed(data.get("name", path.stem), str, f"{path}: name"), path=path)
    sc.title = _typed(data.get("title", ""), str, f"{path}: title")
    sc.description = _typed(data.get("description", ""), str, f"{path}: description")
    for section, schema in _SECTIONS.items():
        if section not in data:
            continue
        table = data[section]
        if not isinstance(table, dict):
            raise ScenarioError(f"{path}: [{section}] must be a table")
        target = getattr(sc, section)
        for key, value in table.items():
            if key not in schema:
                raise ScenarioError(f"{path}: [{section}] unknown key '{key}' (known: {', '.join(schema)})")
            target[key] = _typed(value, schema[key], f"{path}: [{section}] {key}")
    if "system" in data:
        sysfile = Path(_typed(data["system"], str, f"{path}: system"))
        sc.system = sysfile if sysfile.is_absolute() else (path.parent / sysfile)
    run = sc.run
    if run["step"] <= 0 or run["stop"] <= run["start"]:
        raise ScenarioError(f"{path}: [run] needs step > 0 and stop > start (step={run['step']}, "
                            f"start={run['start']}, stop={run['stop']})")
    if run["ordering"] not in ("jacobi", "gauss-seidel"):
        raise ScenarioError(f"{path}: [run] ordering must be 'jacobi' or 'gauss-seidel', got {run['ordering']!r}")
    if run["record"] not in ("default", "all"):
        raise ScenarioError(f"{path}: [run] record must be 'default' or 'all', got {run['record']!r}")
    attacks = data.get("attack", [])
    if not isinstance(attacks, list):
        raise ScenarioError(f"{path}: 'attack' must be an array of tables ([[attack]])")
    for i, a in enumerate(attacks):
        where = f"{path}: [[attack]] #{i + 1}"
        if not isinstance(a, dict):
            raise ScenarioError(f"{where}: must be a table")
        for key in a:
            if key not in _ATTACK:
                raise ScenarioError(f"{where}: unknown key '{key}' (known: {', '.join(_ATTACK)})")
        for key in ("robot", "type", "onset"):
            if key not in a:
                raise ScenarioError(f"{where}: missing '{key}'")
        if a["type"] not in ATTACK_TYPES:
            raise ScenarioError(f"{where}: type must be one of {sorted(ATTACK_TYPES)}, got {a['type']!r}")
        at = Attack(robot=_typed(a["robot"], str, f"{where} robot"), type=a["type"],
                    onset=_typed(a["onset"], float, f"{where} onset"))
        for key in ("duration", "sensor_onset", "sensor_duration"):
            if key in a:
                setattr(at, key, _typed(a[key], float, f"{where} {key}"))
        for key in ("offset", "amplitude", "frequency", "phase"):
            if key in a:
                setattr(at, key, _pair(a[key], f"{where} {key}"))
        if at.duration <= 0:
            raise ScenarioError(f"{where}: duration must be > 0, got {at.duration}")
        sc.attacks.append(at)
    robots = [a.robot for a in sc.attacks]
    if len(set(robots)) != len(robots):
        raise ScenarioError(f"{path}: more than one [[attack]] on one robot")
    if "compare" in data:
        sc.compare = dict(data["compare"])
    for comp, spec in data.get("remote", {}).items():
        where = f'{path}: [remote."{comp}"]'
        if not isinstance(spec, dict):
            raise ScenarioError(f"{where}: must be a table")
        if spec.get("transport") not in REMOTE_TRANSPORTS:
            raise ScenarioError(f"{where}: transport must be one of {REMOTE_TRANSPORTS}, got {spec.get('transport')!r}")
        sc.remote[comp] = dict(spec)
    return sc


def shipped_scenarios() -> list[Path]:
    return sorted(SCENARIO_DIR.glob("*.toml"))


def resolve(name_or_path: str) -> Path:
    """A scenario path from a file path or the name of a shipped scenario."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    shipped = SCENARIO_DIR / f"{name_or_path}.toml"
    if shipped.is_file():
        return shipped
    known = ", ".join(p.stem for p in shipped_scenarios())
    raise ScenarioError(f"no scenario named {name_or_path!r} (shipped: {known})")
