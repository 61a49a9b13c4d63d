"""``formation campaign FILE --out DIR``: a campaign's runs on Dask distributed.

One co-simulation per worker process at a time (a local cluster of ``--workers`` processes
with one thread each, or the cluster of ``--scheduler``). The table grows as runs finish:
``DIR/table/<run>.parquet`` (one row per run and robot; a failed run is one row with its
error) and ``DIR/series/<run>.parquet`` (the per-step residual vectors from arming on, for
re-scoring). A run already in the table is not run again, so a rerun after Ctrl-C or a lost
machine executes only what is missing; a worker that dies has its runs retried elsewhere by
the scheduler. At the end ``DIR/runs.parquet`` holds the whole table (sorted, one row per run
and robot) and ``DIR/campaign.json`` the totals.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import time
from pathlib import Path

import numpy as np

from cosim_core.errors import FormationError, RunInterrupted
from orchestrator.campaign import scoring
from orchestrator.campaign.cluster import CONNECT_TIMEOUT, connect
from orchestrator.campaign.dispatch import IN_FLIGHT_PER_WORKER, BatchSizer, Progress
from orchestrator.campaign.plan import ATTACK_AXES, AXES, Campaign, run_id

logger = logging.getLogger(__name__)


def _summary_rows(res, system, sc, c: Campaign):
    """The single-run summary of the result decimated to the scenario's recording interval
    (the rows a plain run records), per robot."""
    from orchestrator.report.analysis import summarize

    every = max(1, int(round(c.base.run.record_interval / sc.run.step)))
    k = np.rint((res.time - res.time[0]) / sc.run.step).astype(int)
    dec = type(res)(res.columns, res.data[k % every == 0], res.error, res.wall_time, res.steps, res.stats,
                    res.types, res.units)
    base_sc = sc.replace(run={"record_interval": c.base.run.record_interval, "record": "default"})
    s = summarize(dec, system, base_sc)
    return {r: {k2: v for k2, v in d.items() if not isinstance(v, dict | list)} for r, d in s["robots"].items()}


def row_head(rid: str, run: dict) -> dict:
    """The run's columns of its rows: the axes (an attack-free run's attack axes null), the
    ``robot`` axis as ``attack_robot`` (the row's own ``robot`` is the robot the row scores)."""
    clean = run["attack"] == "none"
    return {"run_id": rid, **{k: (None if clean and k in ATTACK_AXES else run[k]) for k in AXES if k != "robot"},
            "stop": run.get("stop"), "attack_robot": None if clean else run["robot"]}


def error_row(c, run: dict, exc: BaseException) -> dict:
    """The one row of a run that ended in an error (no robot scored)."""
    return {**row_head(run_id(c, run), run), "robot": None, "status": "error", "error": f"{type(exc).__name__}: {exc}"}


def arms(sc) -> dict:
    return {"obs": sc.detector.arm_time, "aux": sc.aux_detector.arm_time}


def kind_series(series, robot: str, kind: str, arm: float):
    """(t, residual) of one robot's residual from its arming on, out of a run's stored series
    (a dict of arrays or a pyarrow table)."""
    t = np.asarray(series["time"], dtype=float) if isinstance(series, dict) else series.column("time").to_numpy()
    keep = t >= arm - 1e-9
    return t[keep], scoring.series_residual(series, robot, kind)[keep]


def score_robot(series, robot: str, kind: str, arm: float, model, run: dict, cfg) -> dict:
    """The ``<kind>_*`` columns of one robot's row, from the run's stored series: the one
    scoring path of the table, the report and the re-scoring test."""
    t, r = kind_series(series, robot, kind, arm)
    clean = run["attack"] == "none"
    onset = None if clean else float(run["onset"])
    attacked = onset if not clean and robot == run["robot"] else None
    sc = scoring.score_series(t, r, model, attacked, math.inf if clean else onset, cfg)
    return {f"{kind}_{k}": v for k, v in sc.items()}


def score_key(c: Campaign) -> str:
    """What a row's scores depend on besides its series: the [score] settings, the calibration
    runs and the scoring method's version. A row with another key is re-scored."""
    key = json.dumps({"score": c.score, "calibration": [run_id(c, r) for r in c.calibration_runs],
                      "version": scoring.VERSION}, sort_keys=True, default=str)
    return hashlib.sha1(key.encode()).hexdigest()[:12]


def _scored_rows(c: Campaign, rows: list, series, run: dict, models) -> list:
    cfg = scoring.ScoreConfig(**c.score)
    key = score_key(c)
    out = []
    for row in rows:
        row = {**row, "score_key": key}
        for kind, arm in arms(c.base).items():
            row.update(score_robot(series, row["robot"], kind, arm, models[(row["robot"], kind)], run, cfg))
        out.append(row)
    return out


def rescore(c: Campaign, out: Path, models: dict) -> int:
    """Re-score from their stored series the table's runs scored under another key (other
    [score] settings or calibration runs, an older scoring method): no co-simulation is run
    again. Returns how many runs were re-scored."""
    import pyarrow.parquet as pq

    key, by_id, n = score_key(c), {run_id(c, r): r for r in c.runs}, 0
    for f in sorted((out / "table").glob("*.parquet")):
        rows = pq.read_table(f).to_pylist()
        if f.stem not in by_id or rows[0]["status"] != "ok" or rows[0].get("score_key") == key:
            continue
        run = by_id[f.stem]
        series = pq.read_table(out / "series" / f"{f.stem}.parquet")
        _write(out, f.stem, _scored_rows(c, rows, series, run, models[run["noise"]]), None)
        n += 1
    return n


_KEPT: list = []  # the worker process's KeptMasters, made at its first run


def _worker_kept():
    if not _KEPT:
        import atexit

        from orchestrator.run.build import KeptMasters

        _KEPT.append(KeptMasters())
        atexit.register(_KEPT[0].clear)  # registered after cosim_core.context's: runs before it
    return _KEPT[0]


def run_one(c: Campaign, run: dict, fmu_dir, models=None) -> tuple:
    """(rows, series, timing) of one run, in a worker: never raises for the run's own failure;
    ``timing``: the seconds of its stepping and of the whole task in the worker.
    ``models`` ({(robot, kind): scoring.Model} of the run's noise level) score it; without
    them it is a calibration run (its series only)."""
    from orchestrator.run.runner import ensure_fmus, run_in_memory

    head = row_head(run_id(c, run), run)
    t0 = time.perf_counter()
    try:
        fmu_dir = ensure_fmus(fmu_dir if fmu_dir and Path(fmu_dir).is_dir() else None)
        sc = c.scenario(run)
        sc = sc.replace(run={"record_interval": sc.run.step, "record": "detectors"})
        # in memory (no disk in a worker's hot path); this project's FMUs (not an SSP system's)
        # on the instances of the worker's previous run, reset
        oc = run_in_memory(sc, fmu_dir, summarize=False, kept=_worker_kept() if sc.system is None else None)
        if oc.error is not None:
            raise oc.error
        res = oc.result
        summaries = _summary_rows(res, oc.system, sc, c)
        keep = res.time >= min(arms(sc).values()) - 1e-9
        series = {"time": res.time[keep]}
        for robot in summaries:
            for kind in scoring.KINDS:
                r = scoring.residuals(res, robot, kind)
                for i in range(r.shape[1]):
                    series[f"{robot}.{kind}[{i + 1}]"] = r[keep, i]
        rows = [{**head, "robot": robot, "status": "ok", "error": None, **summ} for robot, summ in summaries.items()]
        rows = rows if models is None else _scored_rows(c, rows, series, run, models)
        import pyarrow as pa

        # the series as Arrow from the worker: the process that writes them only writes
        return rows, pa.table(series), {"step_s": res.wall_time, "task_s": time.perf_counter() - t0}
    except (FormationError, ValueError, OSError) as exc:
        return [error_row(c, run, exc)], None, {"step_s": 0.0, "task_s": time.perf_counter() - t0}


def calibrate_models(c: Campaign, cal_dir: Path) -> dict:
    """{noise: {(robot, kind): scoring.Model}} from the calibration runs' stored series."""
    import pyarrow.parquet as pq

    cfg = scoring.ScoreConfig(**c.score)
    sc = c.base
    longest = max(r["stop"] for r in c.runs)
    models = {}
    for level in sorted({r["noise"] for r in c.runs}):
        tabs = [pq.read_table(cal_dir / "series" / f"{run_id(c, r)}.parquet") for r in c.calibration_for(level)]
        robots = [k.split(".")[0] for k in tabs[0].column_names if k.endswith(".obs[1]")]
        models[level] = {}
        for robot in robots:
            for kind, arm in arms(sc).items():
                rs = [kind_series(tab, robot, kind, arm)[1] for tab in tabs]
                thesis = sc.detector.threshold if kind == "obs" else sc.aux_detector.threshold
                steps = int(round((longest - arm) / sc.run.step)) + 2
                models[level][(robot, kind)] = scoring.calibrate(rs, sc.run.step, thesis, cfg, steps)
    return models


def thresholds_record(c: Campaign, models: dict) -> dict:
    """thresholds.json: per noise level, robot and residual what calibration set, and from what."""
    out = {"fa_per_hour": c.score["fa_per_hour"], "levels": []}
    for level, per in models.items():
        runs = c.calibration_for(level)
        out["levels"].append({"noise": level, "calibration_runs": [run_id(c, r) for r in runs],
                              "seeds": [r["seed"] for r in runs], "stop": runs[0]["stop"], "robots": {
            f"{robot}.{kind}": {"thresholds": m.thresholds, "whitening_order": m.whitener.order,
                                "rank": m.whitener.rank, "calibration_hours": m.hours, "calibration_runs": m.runs,
                                "calibration_crossings": m.crossings} for (robot, kind), m in per.items()}})
    return out


def _write(out: Path, rid: str, rows, series):
    import pyarrow as pa
    import pyarrow.parquet as pq

    if series is not None:
        tmp = out / "series" / f".{rid}.tmp"
        pq.write_table(series if isinstance(series, pa.Table) else pa.table(series), tmp, compression="zstd")
        os.replace(tmp, out / "series" / f"{rid}.parquet")
    tmp = out / "table" / f".{rid}.tmp"
    pq.write_table(pa.Table.from_pylist(rows), tmp)
    os.replace(tmp, out / "table" / f"{rid}.parquet")  # last: a run is in the table once its series is


def finished(out: Path, retry_failed: bool = False) -> set:
    import pyarrow.parquet as pq

    done = set()
    for f in (out / "table").glob("*.parquet"):
        if retry_failed and "error" in pq.read_table(f, columns=["status"]).column("status").to_pylist():
            continue
        done.add(f.stem)
    return done


def read_table(out: Path):
    """The whole table: every run's rows, sorted by run and robot."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    parts = [pq.read_table(f) for f in sorted((Path(out) / "table").glob("*.parquet"))]
    if not parts:
        return pa.table({})
    t = pa.concat_tables(parts, promote_options="permissive")
    robot = [r or "" for r in t.column("robot").to_pylist()]
    order = sorted(range(t.num_rows), key=lambda i: (t.column("run_id")[i].as_py(), robot[i]))
    return t.take(order)


def _cut(models: dict, seconds: float, c: Campaign) -> dict:
    """The models with their per-step arrays cut to ``seconds`` after arming (and a step)."""
    import dataclasses

    k = int(round(seconds / c.base.run.step)) + 2
    return {key: dataclasses.replace(m, mean=m.mean[:k], scale=m.scale[:k]) for key, m in models.items()}


def run_batch(c: Campaign, runs: list, fmu_dir, models: list) -> list:
    """:func:`run_one` for each run of a batch (one task): [(rows, series, timing)]. A run that
    raises what no run should (a bug) is that run's error row, not its batch's."""
    out = []
    for run, m in zip(runs, models):
        t0 = time.perf_counter()
        try:
            out.append(run_one(c, run, fmu_dir, m))
        except Exception as exc:
            out.append(([error_row(c, run, exc)], None, {"step_s": 0.0, "task_s": time.perf_counter() - t0}))
    return out


def _execute(client, c: Campaign, runs, out: Path, fmu_dir: str, models, bar, timing: dict, sizer) -> tuple:
    """Run ``runs`` on the cluster, writing each into ``out`` as its task finishes: (ran,
    failed). Short runs go several to a task (:mod:`.dispatch`). ``models``: per noise level
    the models that score the runs (None: calibration), sent with each task cut to the run's
    own steps (scattered data dies with the worker that holds it). ``timing`` sums the runs'
    stepping and task seconds and counts the tasks."""
    from distributed import as_completed

    prefix = "run" if models is not None else "calibration"
    queue, left = iter(runs), [len(runs)]
    pending, batch_of = as_completed(), {}

    def submit(batch=None):
        if batch is None:
            batch = [r for r in (next(queue, None) for _ in range(sizer.size(left[0]))) if r is not None]
            left[0] -= len(batch)
        if not batch:
            return
        ms = [None if models is None else _cut(models[r["noise"]], r["stop"] - min(arms(c.base).values()), c)
              for r in batch]
        # calibration and scored runs apart: a noise-free calibration run is the scored one's twin
        key = f"{prefix}-{run_id(c, batch[0])}" + (f"+{len(batch) - 1}" if len(batch) > 1 else "")
        fut = client.submit(run_batch, c, batch, fmu_dir, ms, key=key, retries=2)
        batch_of[fut.key] = batch
        pending.add(fut)

    for _ in range(IN_FLIGHT_PER_WORKER * sizer.workers):
        submit()
    ran = failed = 0
    for fut in pending:
        batch = batch_of.pop(fut.key)
        try:
            results = fut.result()  # the results cross from the worker here: a Ctrl-C may land in it
        except RunInterrupted:
            raise  # the user's interrupt, never a failed task (it would be retried and swallowed)
        except Exception as exc:  # the task itself failed (its workers died, retries spent)
            fut.release()
            if len(batch) > 1:  # one run may have killed them: each run again in a task of its own
                for r in batch:
                    submit([r])
                continue
            results = [([error_row(c, r, exc)], None, {}) for r in batch]
        fut.release()
        timing["tasks"] = timing.get("tasks", 0) + 1
        for run, (rows, series, took) in zip(batch, results):
            for k, v in took.items():
                timing[k] = timing.get(k, 0.0) + v
            _write(out, run_id(c, run), rows, series)
            ran += 1
            failed += rows[0]["status"] != "ok"
            if bar:
                bar.update(work=float(run.get("stop", c.stop)))
        sizer.observe([took["task_s"] for rows, _, took in results if took and rows[0]["status"] == "ok"])
        submit()
    return ran, failed


def _calibrated(client, c: Campaign, out: Path, fmu_dir: str, bar, timing: dict, sizer) -> dict:
    """The calibration runs (run where missing), then the models they give (thresholds.json)."""
    cal = out / "calibration"
    for d in ("table", "series"):
        (cal / d).mkdir(parents=True, exist_ok=True)
    done = finished(cal, retry_failed=True)
    todo = [r for r in c.calibration_runs if run_id(c, r) not in done]
    if todo:
        _execute(client, c, todo, cal, fmu_dir, None, bar, timing, sizer)
    bad = [r for r in read_table(cal).to_pylist() if r["status"] != "ok"]
    if bad:
        raise FormationError(f"calibration run {bad[0]['run_id']} failed ({bad[0]['error']}): the thresholds "
                             f"cannot be set; {cal}/table has the others")
    try:
        models = calibrate_models(c, cal)
    except ValueError as exc:
        raise FormationError(f"{c.path}: the calibration runs cannot set the thresholds ({exc})") from None
    (out / "thresholds.json").write_text(json.dumps(thresholds_record(c, models), indent=2) + "\n")
    return models


def run_campaign(c: Campaign, out, workers: int = 2, scheduler: str | None = None, fmu_dir=None,
                 retry_failed: bool = False, progress: bool = True, scheduler_file: str | None = None,
                 connect_timeout: float = CONNECT_TIMEOUT, on_client=None) -> dict:
    """Run what is missing from ``out``'s table (the calibration runs first: they set the
    thresholds that score the others); returns the totals (also in campaign.json)."""
    from orchestrator.run.runner import ensure_fmus

    out = Path(out)
    for d in ("table", "series"):
        (out / d).mkdir(parents=True, exist_ok=True)
    (out / "campaign.toml").write_text(c.text)
    fmu_dir = str(ensure_fmus(fmu_dir))  # built once here, not by every worker
    done, cal_done = finished(out, retry_failed), finished(out / "calibration", True)  # (none: an empty glob)
    todo = [r for r in c.runs if run_id(c, r) not in done]
    cal_todo = [r for r in c.calibration_runs if run_id(c, r) not in cal_done]
    bar = Progress.of_runs([*c.runs, *c.calibration_runs], [*todo, *cal_todo], c.stop) if progress else None
    t0, ran, failed, timing = time.monotonic(), 0, 0, {}
    client, cluster = connect(workers, scheduler, scheduler_file, connect_timeout) if todo or cal_todo \
        else (None, None)
    if on_client is not None and client is not None:
        on_client(client)  # the command line prints the dashboard's link
    if bar and client is not None:
        bar.update(0, first=True)  # at once: the first run to end may be minutes away
    try:
        sizer = BatchSizer(len(client.scheduler_info().get("workers", {}))) if client is not None else None
        models = _calibrated(client, c, out, fmu_dir, bar, timing, sizer)
        rescored = rescore(c, out, models)
        if todo:
            ran, failed = _execute(client, c, todo, out, fmu_dir, models, bar, timing, sizer)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        if bar:
            bar.update(0, final=True)
    return _finish(c, out, ran, failed, t0, workers, scheduler or scheduler_file, rescored, timing)


def _finish(c, out, ran, failed, t0, workers, scheduler, rescored: int = 0, timing=None) -> dict:
    import pyarrow.parquet as pq

    table = read_table(out)
    pq.write_table(table, out / "runs.parquet")
    totals = {"campaign": c.name, "runs": len(c.runs), "ran_now": ran, "failed_now": failed, "rescored_now": rescored,
              "in_table": len(finished(out)), "rows": table.num_rows, "wall_time_s": round(time.monotonic() - t0, 3),
              "workers": workers if scheduler is None else scheduler, **_cost(timing or {})}
    (out / "campaign.json").write_text(json.dumps(totals, indent=2) + "\n")
    return totals


def _cost(timing: dict) -> dict:
    """Where the runs' time went, summed over the runs run now (calibration runs included):
    stepping, the whole task in its worker, and their ratio (1.0: a run costs its steps)."""
    step, task = timing.get("step_s", 0.0), timing.get("task_s", 0.0)
    return {"stepping_s": round(step, 3), "task_s": round(task, 3),
            "task_per_stepping": round(task / step, 3) if step > 0 else None, "tasks": timing.get("tasks", 0)}
