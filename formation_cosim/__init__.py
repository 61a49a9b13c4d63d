"""The Python API of formation-cosim, for scripts and notebooks.

>>> import formation_cosim as fc
>>> r = fc.run("paper1_case2", stop=85, set={"f1.ctrl.detector.threshold": 0.05})
>>> r.summary["robots"]["f1"]["alarm_time"]      # doctest: +SKIP
>>> df = r.to_pandas()                             # one column per recorded signal, indexed by time

[`run`][formation_cosim.run] keeps the results in memory unless ``out`` names a folder (then the folder holds
what ``formation run`` writes: results, metadata, summary, figures, report). [`load`][formation_cosim.load]
reads a scenario (a shipped name, a ``.toml``, an ``.ssp``/``.ssd``), [`export`][formation_cosim.export] writes
its system as an SSP package for another tool, [`campaign`][formation_cosim.campaign] runs a campaign on Dask.

The same checks as the command line apply: a bad scenario, parameter or folder raises a
[`FormationError`][cosim_core.errors.FormationError] subclass with a one-line message; a run that fails
or is interrupted returns its [`Run`][formation_cosim.Run] with ``error`` set and the rows computed up to then.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from cosim_core.errors import FormationError, RunInterrupted
from cosim_core.master import Result
from orchestrator.model.scenario import Scenario

__all__ = ["run", "load", "export", "campaign", "simulate_fmu", "Run", "Scenario", "FormationError", "scenarios",
           "campaigns"]


@dataclass
class Run:
    """One run: its scenario, summary, recorded series, the error that ended it (None: it ran
    to its stop time) and, when it was run into a folder, that folder and its figures."""

    scenario: Scenario
    summary: dict | None
    result: Result = field(repr=False)
    error: BaseException | None = None
    out: Path | None = None
    figures: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.error is None

    @property
    def columns(self) -> list:
        """``"time"``, then ``"<component>.<variable>"`` per recorded signal (``"f1.ctrl.alarm_time"``)."""
        return list(self.result.columns)

    @property
    def units(self) -> dict:
        return dict(zip(self.result.columns, self.result.units)) if self.result.units else {}

    def column(self, name: str) -> np.ndarray:
        """One recorded series by its column name (``"f1.ctrl.residual.norm"``)."""
        return self.result.column(name)

    def to_pandas(self):
        """The recorded series as a ``pandas.DataFrame`` indexed by ``time`` [s], one column per
        signal, with the units in ``df.attrs["units"]`` (needs pandas: the ``campaign`` extra)."""
        import pandas as pd

        res = self.result
        cols = res.columns[1:]
        data = {c: _column_values(res, j + 1) for j, c in enumerate(cols)}
        df = pd.DataFrame(data, index=pd.Index(res.time.astype(float), name="time"))
        df.attrs["units"] = {c: u for c, u in self.units.items() if c != "time"}
        df.attrs["scenario"] = self.scenario.name
        return df

    def to_xarray(self):
        """The recorded series as an ``xarray.Dataset`` over ``time``, units in each variable's
        attributes (needs xarray)."""
        import xarray as xr

        res = self.result
        t = res.time.astype(float)
        units = self.units
        ds = xr.Dataset({c: ("time", _column_values(res, j + 1), {"units": units.get(c, "")})
                         for j, c in enumerate(res.columns[1:])}, coords={"time": ("time", t, {"units": "s"})})
        ds.attrs["scenario"] = self.scenario.name
        return ds

    def save(self, out, figures: bool = True) -> Run:
        """Run the same scenario again into ``out`` (results, summary, figures and report as
        ``formation run`` writes them): the numbers are the same, bit for bit."""
        return run(self.scenario, out=out, figures=figures)


def _column_values(res, j):
    col = res.data[:, j]
    ty = res.types[j] if res.types else "Real"
    return col if ty == "String" else col.astype(float)


def scenarios() -> list[str]:
    """The names of the shipped scenarios."""
    from orchestrator.model.scenario import shipped_scenarios

    return [p.stem for p in shipped_scenarios()]


def campaigns() -> list[str]:
    """The names of the shipped campaigns."""
    from orchestrator.campaign.plan import CAMPAIGN_DIR

    return sorted(p.stem for p in CAMPAIGN_DIR.glob("*.toml"))


def load(scenario: str | Path | Scenario, stop: float | None = None, step: float | None = None,
         start: float | None = None, set: Mapping[str, Any] | None = None, processes: int | None = None,
         **run_keys) -> Scenario:
    """A scenario, checked: a shipped name ([`scenarios`][formation_cosim.scenarios]), a
    ``.toml`` file, an ``.ssp``/``.ssd`` system, or a
    [`Scenario`][orchestrator.model.scenario.Scenario] to change. ``stop``, ``step``,
    ``start``, ``processes`` and any other ``[run]`` key change its run; ``set`` maps
    ``"<component>.<parameter>"`` to a value, as ``--set`` does."""
    from orchestrator.model.scenario import load_scenario, resolve

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(resolve(str(scenario)))
    given = {k: v for k, v in (("stop", stop), ("step", step), ("start", start), ("processes", processes))
             if v is not None}
    given.update(run_keys)
    if given:
        sc = sc.replace(run=given)
    if set:
        sc = sc.replace(overrides=tuple(sc.overrides) + tuple((str(k), v) for k, v in set.items()))
    return sc


def run(scenario: str | Path | Scenario, out: str | Path | None = None, *, fmus: str | Path | None = None,
        figures: bool = True, style: str = "screen", progress=None, **changes) -> Run:
    """Run one scenario (see [`load`][formation_cosim.load] for ``scenario`` and ``changes``:
    ``stop=``, ``set={...}``, ...). With ``out=None`` nothing stays on disk: the results are in
    the returned [`Run`][formation_cosim.Run]. With a folder, ``out`` holds what ``formation run
    --out DIR`` writes into ``DIR/<name>/``, and this run's ``report.md`` and ``report.html``;
    figures are included unless ``figures=False``, drawn in ``style`` (``"screen"`` or
    ``"paper"``: a journal column, no titles, PDF too). ``fmus``: a folder of built FMUs
    (default: this version's, built on first use); ``progress(k, n)`` is called as the run
    goes. Files the scenario's remotes write (a Zenoh ``log``, a CAN ``record``) go into
    ``out``, or without it into the current directory (docs/reference/scenario-files.md,
    "Files")."""
    from orchestrator.run.runner import run as run_one

    sc = load(scenario, **changes)
    if out is not None:
        from orchestrator.report.figures import write_report
        from orchestrator.report.style import use

        oc = run_one(sc, Path(out), fmus, progress=progress, make_figures=figures, style=style)
        if oc.summary is not None:  # report.md and report.html of this run, in its folder
            with use(style):
                write_report([oc.summary], Path(out), {sc.name: list(oc.figures)})
        return Run(sc, oc.summary, oc.result, oc.error, Path(out), list(oc.figures))
    from orchestrator.run.runner import run_in_memory

    oc = run_in_memory(sc, fmus, progress=progress)
    return Run(sc, oc.summary, oc.result, oc.error)


class _StepFinished(RunInterrupted):
    """``step_finished`` returned False: the run ends there, its rows kept (not an error)."""


def simulate_fmu(filename: str | Path, start_time: float | None = None, stop_time: float | None = None,
                 start_values: Mapping[str, Any] | None = None, output: list | None = None,
                 output_interval: float | None = None, step_finished=None,
                 fmus: str | Path | None = None) -> np.ndarray:
    """One FMU co-simulated by this project's master, called as fmpy's ``simulate_fmu``: the
    recorded outputs (``output``: those named, else every one) as a NumPy structured array with
    ``time`` first and fmpy's names (no component prefix). ``start_values``: values of its
    variables by name; ``output_interval``: the communication step (default: the FMU's
    DefaultExperiment step, else 0.01 s); ``step_finished(time, recorder)``: called as fmpy
    calls it, after every step with the time reached (``recorder`` is None here); a falsy
    return ends the run there. A run that fails raises its error."""
    from cosim_core.observers import Observer
    from orchestrator.run.runner import run_in_memory

    class Finished(Observer):  # as fmpy calls it: after each step, the row at the time reached recorded
        def communication_point(self, k, t, outs):
            if k and not step_finished(t, None):  # falsy: the run ends there
                raise _StepFinished(f"step_finished ended the run at t={t:.6g} s", 0)

    sc = load(filename, start=start_time, stop=stop_time, step=output_interval, set=start_values)
    oc = run_in_memory(sc, fmus, observers=[Finished()] if step_finished else (), summarize=False)
    if oc.error is not None and not isinstance(oc.error, _StepFinished):
        raise oc.error
    res, prefix = oc.result, f"{next(iter(oc.system.components))}."
    names = [c.removeprefix(prefix) for c in res.columns[1:]]
    keep = [j for j, n in enumerate(names) if output is None or n in output]
    missing = sorted(set(output or ()) - set(names))
    if missing:
        raise FormationError(f"{filename}: no output named {', '.join(map(repr, missing))} (outputs: "
                             f"{', '.join(names)})")
    data = res.data[:, [j + 1 for j in keep]].astype(float)
    fields = ["time", *(names[j] for j in keep)]
    return np.rec.fromarrays([res.time.astype(float), *data.T], names=fields).view(np.ndarray)


def export(scenario: str | Path | Scenario, path: str | Path, *, fmus: str | Path | None = None,
           portable: bool | None = None) -> Path:
    """Write the scenario's system as an SSP 1.0 package (``.ssp``, FMUs inside) or an unpacked
    ``.ssd`` (FMUs beside it), for OMSimulator, libcosim, ecos or fmpy; returns its path.
    ``portable``: the delays that let masters without feedthrough resolution reproduce the run."""
    from cosim_core.ssp import write_ssp
    from orchestrator.run.build import ensure_fmus, scenario_system

    sc = load(scenario)
    system, _ = scenario_system(sc, ensure_fmus(fmus) if sc.system is None else fmus, portable)
    return Path(write_ssp(system, path, {"start": sc.run.start, "stop": sc.run.stop, "step": sc.run.step}))


def campaign(name_or_path: str | Path, out: str | Path, *, workers: int = 2, scheduler: str | None = None,
             fmus: str | Path | None = None, retry_failed: bool = False, progress: bool = False) -> dict:
    """Run a campaign (a shipped name, [`campaigns`][formation_cosim.campaigns], or a file) into ``out`` on Dask:
    ``workers`` local processes, or the cluster at ``scheduler``. What ``out`` already holds is
    kept (a campaign resumes). Returns the totals; the table is ``out/table`` (Parquet)."""
    from orchestrator.campaign.execute import run_campaign
    from orchestrator.campaign.plan import load_campaign

    c = load_campaign(name_or_path)  # refused there if its runs would write files of their own
    return run_campaign(c, Path(out), workers=workers, scheduler=scheduler, fmu_dir=fmus,
                        retry_failed=retry_failed, progress=progress)
