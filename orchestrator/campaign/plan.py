"""Campaign files (TOML): a base scenario and sweep axes, expanded into runs.

    [campaign]
    name = "detectors"
    scenario = "attack_free"        # base scenario: shipped name or path (its attacks are replaced)
    stop = 20.0                     # [s] each attacked run
    attack_free_stop = 150.0        # [s] each attack-free run (default: stop)
    [campaign.noise]                # deviations at noise level 1 (the [noise] keys of a scenario)
    x = 0.01
    [campaign.profile]              # the attack at magnitude 1: w = m (offset + amplitude sin(f t))
    offset = [1.0, 0.25]
    amplitude = [0.5, 0.125]
    [sweep]                         # the runs: every combination of the axes
    attack = ["none", "fdi", "covert"]
    robot = ["f1", "f2"]
    onset = {range = [13.0, 17.0, 2.0]}   # start, stop (excluded), step
    magnitude = [0.5, 1.0]
    noise = [0.0, 1.0]
    seed = {range = [0, 5]}
    [random]                        # optional: n seeded uniform draws per combination
    n = 4
    seed = 1
    onset = [12.0, 18.0]
    [calibration]                   # attack-free runs per noise level that set the thresholds
    runs = 8                        # (one for noise 0); seeds seed, seed + 1, ... (default 1000000)
    stop = 150.0                    # [s] (default: the longest run's stop)
    [score]                         # the detectors (orchestrator.campaign.scoring.ScoreConfig)
    window = 20
    fa_per_hour = 1.0               # the claim: at most this many false alarms per hour per robot

Axes: attack (none, fdi, covert), robot, onset [s], magnitude, frequency [rad/s], duration [s],
noise (level: a factor on [campaign.noise]), seed (the noise seed). An attack-free run ignores
robot, onset, magnitude, frequency and duration, a noise-free one the seed (one run per
remaining combination). [random]: ``n`` draws per combination of the [sweep] axes, uniform
in each [lo, hi] given. The calibration runs are attack-free runs of the same base scenario
at each noise level of the sweep, with seeds the sweep does not use: the detectors'
thresholds come from them alone (orchestrator.campaign.scoring), never from the runs they score.
Every number is checked as [score]'s are (checks.real, checks.whole): a string is refused.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim_core import checks
from cosim_core.errors import ScenarioError
from orchestrator.model.formation import robot_names, tree_parents
from orchestrator.model.scenario import Attack, NoiseConfig, Scenario, _noise, _pair, load_scenario, resolve

AXES = ("attack", "robot", "onset", "magnitude", "frequency", "duration", "noise", "seed")
ATTACK_AXES = ("robot", "onset", "magnitude", "frequency", "duration")
DEFAULTS = {"attack": "fdi", "robot": "f1", "onset": 15.0, "magnitude": 1.0, "frequency": 0.0,
            "duration": math.inf, "noise": 0.0, "seed": 0}
MAX_RUNS = 1_000_000


@dataclass(frozen=True)
class Campaign:
    name: str
    path: Path
    base: Scenario
    stop: float
    noise: NoiseConfig
    offset: tuple
    amplitude: tuple
    runs: tuple  # dicts of axis values (and "stop"), in expansion order
    score: dict
    text: str
    calibration_runs: tuple = ()  # attack-free runs (dicts as runs) that set the thresholds

    def calibration_for(self, noise: float) -> list:
        return [r for r in self.calibration_runs if r["noise"] == noise]

    def scenario(self, run: dict) -> Scenario:
        """The scenario of one run."""
        attacks = ()
        if run["attack"] != "none":
            m, f = run["magnitude"], run["frequency"]
            attacks = (Attack(robot=run["robot"], type=run["attack"], onset=run["onset"], duration=run["duration"],
                              offset=(m * self.offset[0], m * self.offset[1]),
                              amplitude=(m * self.amplitude[0], m * self.amplitude[1]) if f else (0.0, 0.0),
                              frequency=(f, f)),)
        noise = dataclasses.replace(self.noise.scaled(run["noise"]), seed=int(run["seed"]))
        return self.base.replace(name=f"{self.name}-{run_id(self, run)}", attacks=attacks, noise=noise,
                                 run={"stop": run.get("stop", self.stop)})


def run_id(c: Campaign, run: dict) -> str:
    """A run's name: a hash of what decides its numbers (base scenario, stop, noise, profile, axes)."""
    key = json.dumps({"base": c.base.text, "stop": run.get("stop", c.stop), "noise": dataclasses.asdict(c.noise),
                      "profile": [c.offset, c.amplitude], "run": {k: run[k] for k in AXES}},
                     sort_keys=True, default=str)
    return hashlib.sha1(key.encode()).hexdigest()[:12]


def _axis(name, value, where):
    if isinstance(value, dict):
        if set(value) != {"range"} or not isinstance(value["range"], list) or len(value["range"]) not in (2, 3):
            raise ScenarioError(f"{where}: expected a list or {{range = [start, stop, step]}}, got {value!r}")
        start, stop, *step = (checks.real(-math.inf, math.inf)(x, where) for x in value["range"])
        step = step[0] if step else 1.0
        if step <= 0 or (stop - start) / step > MAX_RUNS:
            raise ScenarioError(f"{where}: range needs a positive step and at most {MAX_RUNS} values")
        whole = all(isinstance(x, int) and not isinstance(x, bool) for x in value["range"])
        value = [start + i * step for i in range(int(math.ceil((stop - start) / step - 1e-9)))]
        value = [int(round(v)) for v in value] if whole else value
    if not isinstance(value, list) or not value:
        raise ScenarioError(f"{where}: expected a non-empty list of values")
    return [_value(name, v, where) for v in value]


def _value(name, v, where):
    if name == "attack":
        return checks.choice(v, where, ("none", "fdi", "covert"))
    if name == "robot":
        return checks.safe_name(v, where)
    if name == "seed":
        return checks.whole(0, 2 ** 32 - 1)(v, where)
    lo = {"magnitude": -1e6, "frequency": 0.0, "duration": 0.0, "noise": 0.0, "onset": 0.0}[name]
    return checks.real(lo, 1e9, lo_open=name == "duration", allow_inf=name == "duration")(v, where)


def _expand(path, sweep, rnd):
    if not isinstance(sweep, dict):
        raise ScenarioError(f"{path}: [sweep] must be a table of axes")
    unknown = set(sweep) - set(AXES)
    if unknown:
        k = sorted(unknown)[0]
        raise ScenarioError(f"{path}: [sweep] unknown axis '{k}'{checks.did_you_mean(k, AXES, 'axes')}")
    axes = {k: _axis(k, v, f"{path}: [sweep] {k}") for k, v in sweep.items()}
    spans, n, gen = {}, 1, None
    if rnd:
        n = checks.whole(1, MAX_RUNS)(rnd.get("n", 1), f"{path}: [random] n")
        gen = np.random.default_rng(checks.whole(0, 2 ** 32 - 1)(rnd.get("seed", 0), f"{path}: [random] seed"))
        for k, v in rnd.items():
            if k in ("n", "seed"):
                continue
            if k not in AXES or k in ("attack", "robot", "seed") or k in axes:
                raise ScenarioError(f"{path}: [random] {k}: not a numeric axis, or also in [sweep]")
            spans[k] = _pair(v, f"{path}: [random] {k}")
    names = list(axes)
    runs, seen = [], set()
    for combo in itertools.product(*(axes[k] for k in names)):
        # n draws per combination, in expansion order: the same file gives the same runs
        draws = {k: [float(x) for x in gen.uniform(lo, hi, n)] for k, (lo, hi) in spans.items()} if spans else {}
        for i in range(n):
            run = {**DEFAULTS, **dict(zip(names, combo)), **{k: v[i] for k, v in draws.items()}}
            if run["attack"] == "none":
                run.update({k: DEFAULTS[k] for k in ATTACK_AXES})
            if run["noise"] == 0:
                run["seed"] = DEFAULTS["seed"]  # no noise: the seed changes nothing
            key = json.dumps(run, sort_keys=True, default=str)
            if key not in seen:
                seen.add(key)
                runs.append(run)
        if len(runs) > MAX_RUNS:
            raise ScenarioError(f"{path}: more than {MAX_RUNS} runs")
    return runs


CAMPAIGN_DIR = Path(__file__).resolve().parents[1] / "campaigns"


def _no_files(base, path) -> None:
    """A campaign's runs are kept in memory: refused if its scenario's remotes write files."""
    from orchestrator.run.paths import refuse_in_campaign

    refuse_in_campaign(base, str(path))


def load_campaign(path) -> Campaign:
    """A campaign file, or the name of a shipped one (orchestrator/campaigns)."""
    path = Path(path)
    if not path.exists() and not path.suffix and (CAMPAIGN_DIR / f"{path}.toml").is_file():
        path = CAMPAIGN_DIR / f"{path}.toml"
    try:
        text = path.read_text()
        data = tomllib.loads(text)
    except FileNotFoundError:
        raise ScenarioError(f"campaign file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot be read ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc})") from None
    extra = set(data) - {"campaign", "sweep", "random", "score", "calibration"}
    if extra:
        raise ScenarioError(f"{path}: unknown table '{sorted(extra)[0]}' (campaign, sweep, random, calibration, "
                            "score)")
    c = data.get("campaign")
    if not isinstance(c, dict) or "scenario" not in c:
        raise ScenarioError(f"{path}: [campaign] with 'scenario' (the base scenario) is needed")
    extra = set(c) - {"name", "scenario", "stop", "attack_free_stop", "noise", "profile"}
    if extra:
        raise ScenarioError(f"{path}: [campaign] unknown key '{sorted(extra)[0]}'")
    name = str(c["scenario"])
    base = load_scenario(Path(name) if Path(name).is_absolute() else
                         path.parent / name if name.endswith(".toml") else resolve(name))
    stop = checks.real(0.0, 1e9, lo_open=True)(c.get("stop", base.run.stop), f"{path}: [campaign] stop")
    free_stop = checks.real(0.0, 1e9, lo_open=True)(c.get("attack_free_stop", stop),
                                                     f"{path}: [campaign] attack_free_stop")
    prof = c.get("profile", {})
    if not isinstance(prof, dict) or set(prof) - {"offset", "amplitude"}:
        raise ScenarioError(f"{path}: [campaign.profile] takes offset and amplitude (pairs)")
    from orchestrator.campaign.scoring import ScoreConfig  # the score table is checked where it is used

    score = checks.typed_table(ScoreConfig, data.get("score", {}), f"{path}: [score]")
    runs = _expand(path, data.get("sweep", {}), data.get("random"))
    f = base.formation
    robots = robot_names(tree_parents(f.robots, f.topology, f.branching))
    first = max(base.detector.arm_time, base.aux_detector.arm_time)
    if max(stop, free_stop) <= first:
        raise ScenarioError(f"{path}: the runs stop before the detectors are armed ({first:g} s)")
    for run in runs:
        run["stop"] = stop if run["attack"] != "none" else free_stop
        if run["attack"] != "none" and run["onset"] < first:
            raise ScenarioError(f"{path}: an onset at {run['onset']:g} s is before the detectors are armed "
                                f"({first:g} s)")
        if run["attack"] != "none" and run["onset"] >= stop:
            raise ScenarioError(f"{path}: an onset at {run['onset']:g} s is not before the stop ({stop:g} s)")
        if run["attack"] != "none" and run["robot"] not in robots:
            raise ScenarioError(f"{path}: [sweep] robot {run['robot']!r} is not a robot of {base.name} "
                                f"({', '.join(robots)})")
    _no_files(base, path)
    return Campaign(name=checks.safe_name(c.get("name", path.stem), f"{path}: [campaign] name"), path=path, base=base,
                    stop=stop, noise=_noise(path, c.get("noise", {}), "campaign.noise"),
                    offset=_pair(prof.get("offset", [1.0, 0.25]), f"{path}: [campaign.profile] offset"),
                    amplitude=_pair(prof.get("amplitude", [0.5, 0.125]), f"{path}: [campaign.profile] amplitude"),
                    runs=tuple(runs), score=dataclasses.asdict(score), text=text,
                    calibration_runs=_calibration(path, data.get("calibration", {}), runs, max(stop, free_stop)))


def _calibration(path, cal, runs, longest: float) -> tuple:
    """The attack-free calibration runs of every noise level of ``runs``."""
    if not isinstance(cal, dict) or set(cal) - {"runs", "stop", "seed"}:
        raise ScenarioError(f"{path}: [calibration] takes runs, stop and seed")
    k = checks.whole(2, 100_000)(cal.get("runs", 8), f"{path}: [calibration] runs")
    cstop = checks.real(0.0, 1e9, lo_open=True)(cal.get("stop", longest), f"{path}: [calibration] stop")
    if cstop < longest:
        raise ScenarioError(f"{path}: [calibration] stop {cstop:g} s is shorter than the runs it calibrates "
                            f"({longest:g} s)")
    seed = checks.whole(0, 2 ** 32 - 1 - k)(cal.get("seed", 1_000_000), f"{path}: [calibration] seed")
    used = {r["seed"] for r in runs}
    out = []
    for level in sorted({r["noise"] for r in runs}):
        for i in range(1 if level == 0 else k):
            if level and seed + i in used:
                raise ScenarioError(f"{path}: [calibration] seed {seed + i} is also a seed of the sweep: the "
                                    "thresholds must come from other runs than those they score")
            out.append({**DEFAULTS, "attack": "none", "noise": level, "seed": 0 if level == 0 else seed + i,
                        "stop": cstop, **{a: DEFAULTS[a] for a in ATTACK_AXES}})
    return tuple(out)
