"""A shipped scenario in third-party masters against this one: export it to SSP, run the
export in each host (libcosim, ecos, fmpy's SSP runner; or the system packed as one FMU
container run by fmpy; :mod:`.thirdparty`), run it here too, and compare detection times and
trajectories.

Used by ``scripts/hosts.py`` (all scenarios, every host) and by the tests (a short version).
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cosim_core.ssp import write_ssp
from fmus.names import ALARM_TIME, AUX, CTRL, PLANT, component
from orchestrator.model.scenario import load_scenario, resolve
from orchestrator.run.runner import run_scenario, scenario_system
from orchestrator.run.thirdparty import run_container, run_in


@dataclass
class HostRun:
    """One host's run of one scenario, compared with this master's."""

    scenario: str
    host: str
    portable: bool
    step: float
    alarms: dict  # robot -> residual alarm time (None: no alarm)
    aux_alarms: dict  # robot -> auxiliary alarm time
    pose_diff: dict  # robot -> max |pose difference| over the run [m]
    wall: float
    ours: dict = field(default_factory=dict)  # this master's {"alarms":..., "aux_alarms":...}

    def steps_apart(self) -> int:
        """The largest difference of an alarm time from this master's, in steps (a missing
        or extra alarm: a large number)."""
        worst = 0
        for mine, theirs in ((self.ours["alarms"], self.alarms), (self.ours["aux_alarms"], self.aux_alarms)):
            for r in mine:
                a, b = mine[r], theirs.get(r)
                if (a is None) != (b is None):
                    return 10**9
                if a is not None:
                    worst = max(worst, int(round(abs(a - b) / self.step)))
        return worst

    def identical(self) -> bool:
        return self.steps_apart() == 0 and all(d == 0.0 for d in self.pose_diff.values())


def _times(values) -> float | None:
    last = float(values[-1])
    return None if last < 0 else last


def compare(name: str, hosts, fmu_dir, portable: bool, stop: float | None = None, work=None) -> list[HostRun]:
    """Run scenario ``name`` here and in each of ``hosts``; one :class:`HostRun` per host."""
    sc = load_scenario(resolve(name))
    stop = sc.run.stop if stop is None else stop
    with tempfile.TemporaryDirectory(prefix="formation_hosts_") as td:
        work = Path(work or td)
        oc = run_scenario(sc, work / "ours", fmu_dir, make_figures=False, portable=portable)
        robots = list(oc.summary["robots"])
        ours = {"alarms": {r: v["alarm_time"] for r, v in oc.summary["robots"].items()},
                "aux_alarms": {r: v["aux_alarm_time"] for r, v in oc.summary["robots"].items()}}
        if stop < sc.run.stop:  # alarms after the shortened run do not count
            for d in ours.values():
                for r, t in d.items():
                    d[r] = t if t is not None and t <= stop + 1e-9 else None
        system, _ = scenario_system(sc, fmu_dir, portable)
        ssp = write_ssp(system, work / f"{sc.name}.ssp", {"start": sc.run.start, "stop": stop, "step": sc.run.step})
        rec = [(component(r, PLANT), v) for r in robots for v in ("pose.x", "pose.y")]
        rec += [(component(r, role), ALARM_TIME) for role in (CTRL, AUX) for r in robots]
        res = oc.result
        mine = res.column("time"), {k: res.column(f"{k[0]}.{k[1]}") for k in rec[:2 * len(robots)]}
        out = []
        for host in hosts:
            t0 = time.perf_counter()
            if host == "container":  # the system packed as one FMU, run by fmpy
                t, data = run_container(system, sc.run.step, stop, rec, work / "container")
            else:
                t, data = run_in(host, ssp, sc.run.step, stop, rec)
            wall = time.perf_counter() - t0
            keep = (mine[0] > 0) & (mine[0] <= stop + 1e-9)
            idx = np.searchsorted(t, mine[0][keep] - 1e-9)
            diff = {}
            for j, key in enumerate(rec[:2 * len(robots)]):
                r = key[0].split(".")[0]
                d = float(np.abs(data[idx, j] - mine[1][key][keep]).max())
                diff[r] = max(diff.get(r, 0.0), d)
            n = len(robots)
            out.append(HostRun(sc.name, host, portable, sc.run.step,
                               {r: _times(data[:, 2 * n + i]) for i, r in enumerate(robots)},
                               {r: _times(data[:, 3 * n + i]) for i, r in enumerate(robots)}, diff, wall, ours))
        return out
