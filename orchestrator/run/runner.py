"""Run a scenario end to end: the system built (:mod:`.build`), the co-simulation, the results
streamed to disk, the records (:mod:`.files`), published, then the figures."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim_core.errors import FormationError, ResultsError, RunInterrupted, ScenarioError, SystemDescriptionError
from cosim_core.master import Result
from cosim_core.results import FiguresNotWritten, ResultsWriter, discard, figures_not_written, publish
from orchestrator.model.formation import robot_names
from orchestrator.model.scenario import Scenario
from orchestrator.report.style import check as check_style
from orchestrator.report.style import use as figure_style

# the system of a scenario (re-exported: a script runs a scenario from this module alone)
from orchestrator.run.build import (
    build_run,
    component_plan,
    ensure_fmus,
    make_components,
    partitions,
    prepare,
    run_window,
    scenario_system,
)
from orchestrator.run.files import FormatNotWritten, read_summary, run_metadata, summary_of, write_records
from orchestrator.run.paths import Staged

logger = logging.getLogger(__name__)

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


def _cosimulate(master, progress, observers=(), sink=None, kept=None) -> Result:
    """Set up, run (the rows to ``sink`` as they come, if any), close the sink, terminate;
    with ``kept`` (:class:`~.build.KeptMasters`) a run that ended well leaves its master and
    instances there for the next run of the same shape."""
    res = None
    try:
        try:
            master.setup()
            res = master.run(progress, sink=sink, observers=observers)
            return res
        except (SystemDescriptionError, ScenarioError):
            raise  # bad input (an FMU that does not load, a parameter it lacks): not a run
        except FormationError as exc:  # failed or stopped during setup: nothing computed
            return Result(master.columns, np.zeros((0, len(master.columns))), exc)
    finally:
        try:
            if sink is not None:
                sink.close()  # the results first: a terminate may wait on a link that is gone
        finally:
            if kept is not None and res is not None and res.error is None and getattr(master, "shape", None):
                kept.give(master.shape, master)
            else:
                master.terminate()


def _run_into(master, stage: Path, progress, observers=()) -> Result:
    """:func:`_cosimulate` with the rows written into ``stage/results.csv`` as they come."""
    return _cosimulate(master, progress, observers, ResultsWriter(stage / "results.csv", master.columns,
                                                                  master.column_types))


def run_in_memory(sc: Scenario, fmu_dir=None, progress=None, components=None, portable: bool | None = None,
                  observers=(), summarize: bool = True, kept=None) -> Outcome:
    """Run one scenario with nothing written to disk: the results and (unless ``summarize`` is
    false) the summary in the returned :class:`Outcome` (``out_dir`` None). Failures and
    interrupts as :func:`run`. ``kept`` (:class:`~.build.KeptMasters`): the FMU instances of
    the previous run of a system of the same shape are reset and reused, and this run's kept."""
    system, _, profile, _, master = build_run(sc, fmu_dir, portable, components, kept)
    res = _cosimulate(master, progress, observers, kept=kept)
    if isinstance(res.error, ResultsError):
        raise res.error
    summary = summary_of(res, system, profile, sc) if summarize else None
    return Outcome(sc, summary, res, [], None, system, res.error, profile)


def _lost(exc, res, out_dir):
    """The error of a run whose records could not all be written: an interrupt stays one (the
    command line stops there); else the loss, with the run's own error if it had one."""
    if isinstance(exc, RunInterrupted) or isinstance(res.error, RunInterrupted):
        return exc if isinstance(exc, RunInterrupted) else res.error
    return ResultsError(f"{out_dir}: {exc}" + (f" (the run had failed first: {res.error})" if res.error else ""))


def run(sc: Scenario, out_dir, fmu_dir=None, progress=None, make_figures=True,
        components=None, portable: bool | None = None, observers=(), style: str | None = None) -> Outcome:
    """Run one scenario into ``out_dir`` (replaced whole, see :mod:`.results`). A failure or
    an interrupt of the run is the returned :class:`Outcome`'s ``error``, with what was
    computed up to then on disk; bad input (a scenario, an FMU or a folder that cannot be used)
    raises. ``observers``: more :class:`~cosim_core.observers.Observer` objects of the run (``--live``);
    ``style``: the figures' (:mod:`orchestrator.report.style`, default screen)."""
    check_style(style)
    if observers and sc.run.processes > 1:
        raise ScenarioError(f"{sc.name}: observers (such as --live) watch a run in one process, not "
                            f"{sc.run.processes} ([run] processes = 1)")
    if sc.run.format == "parquet":
        import importlib.util

        if importlib.util.find_spec("pyarrow") is None:
            raise ScenarioError(f"{sc.name}: results as Parquet need pyarrow: pip install 'formation-cosim[campaign]'")
    elif sc.run.format == "mcap":
        from orchestrator.run.mcap_log import check_available

        check_available(sc.name)
    out_dir = Path(out_dir)
    staged = Staged(out_dir)  # the files the remotes write go there too (orchestrator.run.paths)
    try:
        system, experiment, profile, window, master = build_run(sc, fmu_dir, portable, components,
                                                                files=staged.folder)
    except BaseException:
        staged.discard()
        raise
    meta = run_metadata(sc, system, experiment, window)
    stage = staged()
    try:
        res = _run_into(master, stage, progress, observers)
        if isinstance(res.error, ResultsError):
            raise res.error
        try:
            summary = write_records(res, system, profile, sc, meta, stage)
        except (RunInterrupted, FormatNotWritten) as exc:  # the results (or their journal) and summary
            publish(stage, out_dir)
            return Outcome(sc, read_summary(out_dir), res, [], out_dir, system, _lost(exc, res, out_dir), profile)
        publish(stage, out_dir)
    except ResultsError as exc:
        discard(stage)
        raise _named(exc, stage, out_dir) from None
    except BaseException:
        discard(stage)
        raise
    try:  # the results are published: the figures go into the published folder
        with figure_style(style):
            figs = _figures(res, system, profile, sc, meta, summary, out_dir) if make_figures else []
    except RunInterrupted as exc:
        return Outcome(sc, summary, res, [], out_dir, system, exc, profile)
    except FiguresNotWritten as exc:  # the results are kept, with status "error"
        error = ResultsError(f"{out_dir}: {exc}")
        return Outcome(sc, read_summary(out_dir), res, [], out_dir, system, error, profile)
    logger.info("%s: %d rows in %s (%.2f s)", sc.name, len(res.time), out_dir, res.wall_time)
    return Outcome(sc, summary, res, figs, out_dir, system, res.error, profile)


def _named(exc, stage, out_dir):
    """``exc`` naming the user's folder, never the staging folder."""
    exc.args = tuple(str(a).replace(str(stage), str(out_dir)) for a in exc.args) or exc.args
    return exc


def run_scenario(*args, **kw) -> Outcome:
    """:func:`run`, raising the error that ended the run (what was computed is on disk)."""
    outcome = run(*args, **kw)
    if outcome.error is not None:
        raise outcome.error
    return outcome


__all__ = ["run", "run_in_memory", "run_scenario", "Outcome", "scenario_system", "ensure_fmus", "make_components",
           "FormationError", "robot_names", "component_plan", "partitions", "prepare", "run_window"]
