"""Files of a run beside results.csv: metadata.json (with the revision), summary.json,
results.parquet or results.mcap (from results.csv, the journal, kept when they cannot be written)."""

from __future__ import annotations

import json
import os
import platform
from importlib import metadata
from pathlib import Path

from cosim_core import interrupt
from cosim_core.errors import ResultsError, RunInterrupted
from cosim_core.results import write_json


def write_parquet(res, path) -> None:
    """results.parquet: the same columns, each field's unit and FMI type in its metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols, fields = [], []
    for j, name in enumerate(res.columns):
        ty = res.types[j] if res.types else "Real"
        col = res.data[:, j]
        arr = pa.array([str(x) for x in col]) if ty == "String" else pa.array(col.astype(float))
        cols.append(arr)
        fields.append(pa.field(name, arr.type, metadata={"unit": (res.units[j] if res.units else "") or "",
                                                         "type": ty}))
    pq.write_table(pa.Table.from_arrays(cols, schema=pa.schema(fields)), path)


def revision():
    """The project's git revision (``+dirty`` with local changes), or None outside a checkout."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5)
        if rev.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return rev.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def versions() -> dict:
    """The versions of Python, this project, its FMI packages and the FMUs' core (metadata.json)."""
    out = {"python": platform.python_version()}
    for pkg in ("formation-cosim", "fmpy", "pythonfmu", "numpy"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    from fmus.build import core_hash

    out["fmu_core"] = core_hash()
    return out


def run_metadata(sc, system, experiment, window) -> dict:
    """metadata.json of a run: what ran, from which files and versions, with which window."""
    import datetime

    run = sc.run
    return {"scenario": sc.name, "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "revision": revision(), "command_line_parameters": [list(o) for o in sc.overrides],
            "scenario_file": str(sc.path) if sc.path else None,
            "scenario_text": sc.text, "versions": versions(),
            "step": window["step"], "start": window["start"], "stop": window["stop"], "ordering": run.ordering,
            "processes": run.processes, "record_interval": window["record_interval"],
            "seed": "nn.seed parameter of each controller (default 1)",
            "parameters": {n: s.parameters for n, s in system.components.items()},
            "sources": {n: s.source for n, s in system.components.items()}, "experiment_in_system": experiment}


def write_records(res, system, profile, sc, meta, stage) -> dict:
    """metadata.json and summary.json of a run, into the staging folder. A Ctrl-C or SIGTERM
    while they are written waits until they are (then the command stops before the figures):
    what was computed is never left without its summary. Results as Parquet or MCAP that
    cannot be written (a full disk) raise :class:`FormatNotWritten` once the records say so:
    the rows stay in the journal, results.csv."""
    with interrupt.guard():
        summary, lost = _summarize_into(res, system, profile, sc, meta, stage)
        got = interrupt.pending()
    if got is not None:
        raise RunInterrupted(f"stopped by {interrupt.describe(got)} after the run had finished (results and "
                             f"summary written, no figures)", got)
    if lost is not None:
        raise lost
    return summary


class FormatNotWritten(ResultsError):
    """results.parquet or results.mcap could not be written: the run is kept with its rows in
    results.csv (the journal) and status "error"."""


def status_of(res) -> str:
    """A run's status: ok (to its stop time), interrupted or error."""
    return "ok" if res.error is None else "interrupted" if isinstance(res.error, RunInterrupted) else "error"


def summary_of(res, system, profile, sc) -> dict:
    """summary.json of a run (on disk or in memory alike)."""
    if len(res.time) <= 1:  # nothing to summarize but the outcome (the report still lists it)
        return {"scenario": sc.name, "title": sc.title, "status": status_of(res),
                "error": None if res.error is None else str(res.error),
                "simulated_until": float(res.time[-1]) if len(res.time) else None}
    summary = profile.summary(res, system, sc)
    summary["status"] = status_of(res)
    summary["compare"] = sc.compare
    summary["stats"] = res.stats
    return summary


def _summarize_into(res, system, profile, sc, meta, stage) -> tuple:
    meta["status"] = status_of(res)
    meta["error"] = None if res.error is None else str(res.error)
    meta["wall_time_s"] = res.wall_time
    meta["stats"] = res.stats
    meta["units"] = dict(zip(res.columns, res.units)) if res.units else {}
    summary = summary_of(res, system, profile, sc)
    lost = None
    if sc.run.format in ("parquet", "mcap"):
        lost = _convert(res, system, sc, meta, summary, stage)
    if lost is not None:  # the records say what is missing, before anything else is written; a status the
        for record in (meta, summary):  # run had (interrupted, an error) is kept, the loss added to its error
            first = record.get("error")
            record.update(status=record.get("status") if first else "error",
                          error=f"{first}; {lost}" if first else str(lost))
    write_json(stage / "metadata.json", meta)
    write_json(stage / "summary.json", summary)
    return summary, lost


def _convert(res, system, sc, meta, summary, stage):
    """The journal (results.csv) into results.<format>, then removed; None, or (the file
    could not be written) :class:`FormatNotWritten` with the cut file removed and the
    journal kept."""
    path = stage / f"results.{sc.run.format}"
    try:
        if sc.run.format == "parquet":
            write_parquet(res, path)
        else:
            from orchestrator.run.mcap_log import write_mcap

            write_mcap(res, system, sc, meta, summary, path)
    except OSError as exc:  # pyarrow's errors name no strerror, only their errno in the text
        path.unlink(missing_ok=True)
        why = exc.strerror or (os.strerror(exc.errno) if exc.errno else str(exc))
        return FormatNotWritten(f"{path.name} cannot be written ({why}); the rows are kept in results.csv")
    (stage / "results.csv").unlink()
    return None


def read_summary(out_dir):
    """summary.json of a published run folder, or None."""
    try:
        return json.loads((Path(out_dir) / "summary.json").read_text())
    except (OSError, ValueError):
        return None
