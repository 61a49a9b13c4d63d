"""Scenario files (TOML): which system, which attacks, mitigation, step, duration, thresholds.

See docs/reference/scenario-files.md for the schema; the shipped scenarios are in
``orchestrator/scenarios``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from cosim_core import checks
from cosim_core.errors import ScenarioError
from cosim_core.transports import from_file, parse_options
from orchestrator.model.formation_config import MAX_ROBOTS, FormationConfig, formation_table  # noqa: F401

SYSTEM_SUFFIXES = (".ssp", ".ssd", ".fmu")  # files run as they are (a single FMU: as fmpy simulate does)
SCENARIO_DIR = Path(__file__).resolve().parents[1] / "scenarios"
FOREVER = 1e9  # the attacker FMU's "for ever" duration

_TOP = {"name", "title", "description", "formation", "system", "run", "detector", "aux_detector", "mitigation",
        "attack", "compare", "remote", "noise", "parameters"}
_ATTACK = {"robot": str, "type": str, "onset": float, "duration": float, "offset": list, "amplitude": list,
           "frequency": list, "phase": list, "sensor_onset": float, "sensor_duration": float}
ATTACK_TYPES = {"fdi": 1, "covert": 2}
opt, real = checks.opt, checks.real


FORMATS = ("csv", "parquet", "mcap")  # what results.<format> a run writes (--format, [run] format)


@dataclass(frozen=True)
class RunConfig:
    """``[run]``: the communication step size [s], the interval, ordering and recording."""

    step: float = opt(0.01, real(checks.MIN_STEP, 10.0))
    start: float = opt(0.0, real(-1e9, 1e9))
    stop: float = opt(150.0, real(-1e9, 1e9))
    ordering: str = opt("jacobi", checks.one_of("jacobi", "gauss-seidel"))
    record_interval: float = opt(0.05, real(0.0, 1e9, lo_open=True))
    record: str = opt("default", checks.one_of("default", "all", "detectors"))  # detectors: + residual vectors
    realtime: float | None = opt(None, real(0.0, 1e3, lo_open=True))  # None: as fast as possible
    format: str = opt("csv", checks.one_of(*FORMATS))  # results.csv, .parquet or .mcap
    processes: int = opt(1, checks.whole(1, 64))  # > 1: whole robots in that many worker processes


@dataclass(frozen=True)
class DetectorConfig:
    """``[detector]`` and ``[aux_detector]``: norm threshold and the time it is armed from [s]."""

    threshold: float = opt(0.01, real(0.0, 1e9, lo_open=True))
    arm_time: float = opt(10.0, real(0.0, 1e9))


@dataclass(frozen=True)
class MitigationConfig:
    """``[mitigation]``: the FLNN switched on ``delay`` seconds after a robot's own alarm."""

    enable: bool = opt(False, checks.flag)
    delay: float = opt(5.0, real(0.0, 1e9))


NOISE_CHANNELS = ("x", "y", "theta", "v", "w", "L", "psi", "tau_v", "tau_w")
_std = real(0.0, 1e3)


@dataclass(frozen=True)
class NoiseConfig:
    """``[noise]``: seeded Gaussian measurement noise (standard deviations of x, y [m], theta
    [rad], v [m/s], w [rad/s], L [m], psi [rad]) and actuator disturbance (tau_v [N], tau_w
    [N.m]) on every robot's channels; ``[noise.<robot>]`` sets a robot's own deviations."""

    seed: int = opt(0, checks.whole(0, 2 ** 32 - 1))
    x: float = opt(0.0, _std)
    y: float = opt(0.0, _std)
    theta: float = opt(0.0, _std)
    v: float = opt(0.0, _std)
    w: float = opt(0.0, _std)
    L: float = opt(0.0, _std)
    psi: float = opt(0.0, _std)
    tau_v: float = opt(0.0, _std)
    tau_w: float = opt(0.0, _std)
    robots: tuple = ()  # ((robot, {channel: deviation}), ...)

    def deviations(self, robot: str) -> dict:
        own = dict(self.robots).get(robot, {})
        return {c: own.get(c, getattr(self, c)) for c in NOISE_CHANNELS}

    def scaled(self, factor: float) -> NoiseConfig:
        """Every deviation times ``factor`` (a campaign's noise level)."""
        robots = tuple((r, {c: d * factor for c, d in t.items()}) for r, t in self.robots)
        return dataclasses.replace(self, robots=robots, **{c: getattr(self, c) * factor for c in NOISE_CHANNELS})

    @property
    def active(self) -> bool:
        return any(any(self.deviations(r).values()) for r, _ in self.robots) or any(
            getattr(self, c) for c in NOISE_CHANNELS)


def _noise(path, table, section: str = "noise") -> NoiseConfig:
    where = f"{path}: [{section}]"
    if not isinstance(table, dict):
        raise ScenarioError(f"{where}: must be a table")
    own = {k: v for k, v in table.items() if isinstance(v, dict)}
    base = checks.typed_table(NoiseConfig, {k: v for k, v in table.items() if k not in own}, where)
    robots = []
    for robot, t in own.items():
        checks.safe_name(robot, f"{where} robot")
        if "seed" in t:
            raise ScenarioError(f"{path}: [{section}.{robot}]: the seed is the [{section}] table's (one per run)")
        checked = checks.typed_table(NoiseConfig, t, f"{path}: [{section}.{robot}]")
        robots.append((robot, {c: getattr(checked, c) for c in t}))
    return dataclasses.replace(base, robots=tuple(robots))


_SECTIONS = {"run": RunConfig, "detector": DetectorConfig,
             "aux_detector": DetectorConfig, "mitigation": MitigationConfig}


@dataclass(frozen=True)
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


@dataclass(frozen=True)
class Scenario:
    """A scenario, loaded once and checked (`load_scenario`); change it with `replace`. Its
    fields are the file's tables (`formation`, `run`, `detector`, `aux_detector`, `mitigation`,
    `noise`, `attacks`, `remote`) and `overrides`, the ``("<component>.<variable>", value)``
    pairs of ``[parameters]`` and ``--set``."""

    name: str
    path: Path | None
    title: str = ""
    description: str = ""
    formation: FormationConfig = FormationConfig()
    system: Path | None = None
    run: RunConfig = RunConfig()
    detector: DetectorConfig = DetectorConfig()
    aux_detector: DetectorConfig = DetectorConfig(threshold=0.005)
    mitigation: MitigationConfig = MitigationConfig()
    noise: NoiseConfig = NoiseConfig()
    attacks: tuple = ()
    compare: dict = field(default_factory=dict)
    remote: dict = field(default_factory=dict)  # component -> its checked [remote.*] table
    text: str | None = None  # the file as read (kept in the run's metadata)
    overrides: tuple = ()  # ("<component>.<parameter>", value): [parameters], then the command line's --set
    run_given: frozenset = frozenset()  # [run] keys the file sets (the others: the system's DefaultExperiment)

    @property
    def onset(self) -> float | None:
        return min((a.onset for a in self.attacks), default=None)

    def replace(self, run: dict | None = None, **changes) -> Scenario:
        """A copy with ``changes`` (fields of the scenario) and ``run`` (fields of [run]); the
        remote tables given are checked as on load, ``formation={...}`` as a ``[formation]``
        table (with ``followers``) over the scenario's, ``parameters={"<component>": {...}}`` as
        ``[parameters]`` tables (added to the overrides)."""
        if "remote" in changes:
            changes["remote"] = _remote_tables(self.path or Path("."), changes["remote"], confined=False)
        if isinstance(changes.get("formation"), dict):
            changes["formation"] = formation_table(f"{self.path}:", changes["formation"], self.formation)
        if isinstance(changes.get("parameters"), dict):
            changes["overrides"] = tuple(self.overrides) + _parameters(self.path, changes.pop("parameters"))
        if run:
            checked = checks.typed_table(RunConfig, run, f"{self.path}: [run]")
            changes["run"] = dataclasses.replace(self.run, **{k: getattr(checked, k) for k in run})
            changes["run_given"] = self.run_given | set(run)
            _check_run(self.path, changes["run"])
        return dataclasses.replace(self, **changes)


def _parameters(path, table) -> tuple:
    """``[parameters."<component>"]`` tables of ``"<variable>" = value`` (numbers, true/false,
    text), as ``--set <component>.<variable>=value`` (given after them, --set wins)."""
    where = f"{path}: [parameters]"
    if not isinstance(table, dict):
        raise ScenarioError(f"{where}: must be tables [parameters.\"<component>\"] of \"<variable>\" = value")
    out = []
    for comp, values in table.items():
        if not isinstance(values, dict):
            raise ScenarioError(f'{where}: "{comp}" must be a table [parameters."{comp}"] of "<variable>" = value '
                                f"(a name with dots in quotes), got {values!r}")
        for var, value in values.items():
            if isinstance(value, dict):
                raise ScenarioError(f'{where} "{comp}": "{var}" is a table; quote a variable name with dots: '
                                    f'"{var}.{next(iter(value), "")}" = ...')
            finite = not isinstance(value, float) or math.isfinite(value)
            if not isinstance(value, bool | int | float | str) or not finite:
                raise ScenarioError(f'{where} "{comp}" "{var}": expected a finite number, true/false or text, '
                                    f"got {value!r}")
            out.append((f"{comp}.{var}", value))
    return tuple(out)


def _typed(value, want, where):
    if want is float:
        if isinstance(value, str):
            raise ScenarioError(f"{where}: expected a number, got str {value!r}")
        return checks.number(value, where, allow_inf=True)  # the bounds below decide on inf
    if not isinstance(value, want) or (want is int and isinstance(value, bool)):
        raise ScenarioError(f"{where}: expected {want.__name__}, got {type(value).__name__} {value!r}")
    return value


def _pair(value, where):
    if not isinstance(value, list) or len(value) != 2:
        raise ScenarioError(f"{where}: expected a pair of numbers [v, w], got {value!r}")
    return (real(-1e6, 1e6)(value[0], where), real(-1e6, 1e6)(value[1], where))


def system_scenario(path) -> Scenario:
    """A system file (.ssp, .ssd) or a single FMU run as it is: its DefaultExperiment, every
    output recorded."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"system file not found: {path}")
    stem = "".join(c if c.isalnum() or c in "._-" else "_" for c in path.stem) or "system"
    return Scenario(name=checks.safe_name(stem, f"{path}: name"), path=path, title=f"system {path.name}",
                    system=path)


def load_scenario(path) -> Scenario:
    """Parse and check a scenario file (or take a system file as one, :func:`system_scenario`);
    every error names the file and the key."""
    path = Path(path)
    if path.suffix.lower() in SYSTEM_SUFFIXES:
        return system_scenario(path)
    text, data = _read(path)
    unknown = set(data) - _TOP
    if unknown:
        key = sorted(unknown)[0]
        raise ScenarioError(f"{path}: unknown key '{key}'{checks.did_you_mean(key, _TOP)}")
    kw = {"name": checks.safe_name(data.get("name", path.stem), f"{path}: name"), "path": path, "text": text,
          "title": _typed(data.get("title", ""), str, f"{path}: title"),
          "description": _typed(data.get("description", ""), str, f"{path}: description")}
    if "formation" in data:
        kw["formation"] = formation_table(f"{path}:", data["formation"])
    if "parameters" in data:
        kw["overrides"] = _parameters(path, data["parameters"])
    for section, cls in _SECTIONS.items():
        if section in data:
            base = dataclasses.asdict(getattr(Scenario, section)) if section == "aux_detector" else {}
            table = data[section] if not isinstance(data[section], dict) else {**base, **data[section]}
            kw[section] = checks.typed_table(cls, table, f"{path}: [{section}]")
    if "system" in data:
        sysfile = Path(_typed(data["system"], str, f"{path}: system"))
        kw["system"] = sysfile if sysfile.is_absolute() else (path.parent / sysfile)
    _check_run(path, kw.get("run", RunConfig()))
    kw["run_given"] = frozenset(data["run"]) if isinstance(data.get("run"), dict) else frozenset()
    kw["attacks"] = tuple(_attacks(path, data.get("attack", [])))
    if "noise" in data:
        kw["noise"] = _noise(path, data["noise"])
    if "compare" in data:
        cmp = data["compare"]
        if not isinstance(cmp, dict) or set(cmp) - {"baseline"}:
            raise ScenarioError(f"{path}: [compare] must be a table with the key 'baseline' (a scenario name), "
                                f"got {cmp!r}")
        if "baseline" in cmp:
            checks.safe_name(cmp["baseline"], f"{path}: [compare] baseline")
        kw["compare"] = dict(cmp)
    kw["remote"] = _remote_tables(path, data.get("remote", {}))
    return Scenario(**kw)


def _read(path: Path) -> tuple[str, dict]:
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in SCENARIO_DIR.glob("*.toml")))
        raise ScenarioError(f"scenario file not found: {path} (shipped scenarios: {known})")
    try:
        raw = path.read_bytes()
        if len(raw) > 1 << 20:
            raise ScenarioError(f"{path}: {len(raw)} bytes; a scenario file is at most 1 MiB")
        text = raw.decode("utf-8")
        return text, tomllib.loads(text)
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not a text file (not UTF-8 at byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc})") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot be read ({exc.strerror or exc})") from None


def _check_run(path, run: RunConfig) -> None:
    if run.stop <= run.start:
        raise ScenarioError(f"{path}: [run] needs stop > start (start={run.start}, stop={run.stop})")
    n_steps = (run.stop - run.start) / run.step
    if n_steps > checks.MAX_STEPS:
        raise ScenarioError(f"{path}: [run] {n_steps:.3g} communication steps (stop - start) / step; at most "
                            f"{checks.MAX_STEPS}")


def _attacks(path, tables) -> list:
    if not isinstance(tables, list):
        raise ScenarioError(f"{path}: 'attack' must be an array of tables ([[attack]])")
    attacks = [_attack(a, f"{path}: [[attack]] #{i + 1}") for i, a in enumerate(tables)]
    robots = [a.robot for a in attacks]
    if len(set(robots)) != len(robots):
        raise ScenarioError(f"{path}: more than one [[attack]] on one robot")
    return attacks


def _attack(a, where) -> Attack:
    if not isinstance(a, dict):
        raise ScenarioError(f"{where}: must be a table")
    for key in a:
        if key not in _ATTACK:
            raise ScenarioError(f"{where}: unknown key '{key}'{checks.did_you_mean(key, _ATTACK)}")
    for key in ("robot", "type", "onset"):
        if key not in a:
            raise ScenarioError(f"{where}: missing '{key}'")
    if not isinstance(a["type"], str) or a["type"] not in ATTACK_TYPES:
        raise ScenarioError(f"{where}: type must be one of {sorted(ATTACK_TYPES)}, got {a['type']!r}")
    kw = {"robot": checks.safe_name(a["robot"], f"{where} robot"), "type": a["type"],
          "onset": real(0.0, 1e9)(a["onset"], f"{where} onset")}
    for key, forever in (("duration", True), ("sensor_onset", False), ("sensor_duration", True)):
        if key in a:
            kw[key] = real(0.0, 1e9, lo_open=forever, allow_inf=forever)(a[key], f"{where} {key}")
    for key in ("offset", "amplitude", "frequency", "phase"):
        if key in a:
            kw[key] = _pair(a[key], f"{where} {key}")
    return Attack(**kw)


def _remote_tables(path, remote, confined: bool = True) -> dict:
    """The ``[remote.*]`` tables, every key checked now (used at run time). From the file
    (``confined``): its paths under the rule of :func:`cosim_core.transports.from_file` (read
    in the scenario's folder, written in the run's); given in Python (:meth:`Scenario.replace`):
    the files read relative to the scenario's folder, any path taken as given."""
    if not isinstance(remote, dict):
        raise ScenarioError(f'{path}: remote must be tables [remote."<component>"], got {remote!r}')
    out = {}
    for comp, spec in remote.items():
        where = f'{path}: [remote."{comp}"]'
        if confined:
            out[comp] = from_file(spec, where, ScenarioError, path.parent)
            continue
        transport, _ = parse_options(spec, where)
        spec = dict(spec)
        for key, kind in checks.path_fields(transport.options).items():
            if kind == "read" and isinstance(spec.get(key), str) and not Path(spec[key]).is_absolute():
                spec[key] = str(path.parent / spec[key])
        out[comp] = spec
    return out


def shipped_scenarios() -> list[Path]:
    return sorted(SCENARIO_DIR.glob("*.toml"))


def resolve(name_or_path: str) -> Path:
    """A scenario path from a file path or the name of a shipped scenario."""
    p = Path(name_or_path)
    if p.suffix.lower() in (".toml", *SYSTEM_SUFFIXES) or p.exists():
        return p
    shipped = SCENARIO_DIR / f"{name_or_path}.toml"
    if shipped.is_file():
        return shipped
    known = ", ".join(p.stem for p in shipped_scenarios())
    raise ScenarioError(f"no scenario named {name_or_path!r} (shipped: {known})")
