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

import json
import logging
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .campaign import AXES, Campaign, run_id
from .core.errors import FormationError

logger = logging.getLogger(__name__)
IN_FLIGHT_PER_WORKER = 4


def _summary_rows(res, system, sc, c: Campaign):
    """The single-run summary of the result decimated to the scenario's recording interval
    (the rows a plain run records), per robot."""
    from .analysis import summarize

    every = max(1, int(round(c.base.run.record_interval / sc.run.step)))
    k = np.rint((res.time - res.time[0]) / sc.run.step).astype(int)
    dec = type(res)(res.columns, res.data[k % every == 0], res.error, res.wall_time, res.steps, res.stats,
                    res.types, res.units)
    base_sc = sc.replace(run={"record_interval": c.base.run.record_interval, "record": "default"})
    s = summarize(dec, system, base_sc)
    return {r: {k2: v for k2, v in d.items() if not isinstance(v, dict | list)} for r, d in s["robots"].items()}


def row_head(rid: str, run: dict) -> dict:
    """The run's columns of its rows: the axes, the ``robot`` axis as ``attack_robot`` (the
    row's own ``robot`` is the robot the row scores)."""
    return {"run_id": rid, **{k: run[k] for k in AXES if k != "robot"},
            "attack_robot": run["robot"] if run["attack"] != "none" else None}


def run_one(c: Campaign, run: dict, fmu_dir) -> tuple:
    """(rows, series) of one run, in a worker: never raises for the run's own failure."""
    from . import scoring
    from .runner import ensure_fmus, run_scenario, scenario_system

    rid = run_id(c, run)
    head = row_head(rid, run)
    cfg = scoring.ScoreConfig(**c.score)
    try:
        fmu_dir = ensure_fmus(fmu_dir if fmu_dir and Path(fmu_dir).is_dir() else None)
        sc = c.scenario(run)
        sc = sc.replace(run={"record_interval": sc.run.step, "record": "detectors"})
        with tempfile.TemporaryDirectory(prefix="formation-run-") as td:
            res = run_scenario(sc, Path(td) / rid, fmu_dir, make_figures=False).result
        system, _ = scenario_system(sc, fmu_dir)
        summaries = _summary_rows(res, system, sc, c)
        t = res.time
        onset = None if run["attack"] == "none" else float(run["onset"])
        keep = t >= min(sc.detector.arm_time, sc.aux_detector.arm_time)
        series = {"time": t[keep]}
        rows = []
        for robot, summ in summaries.items():
            row = {**head, "robot": robot, "status": "ok", "error": None, **summ}
            for kind, (arm, thr) in {"obs": (sc.detector.arm_time, sc.detector.threshold),
                                     "aux": (sc.aux_detector.arm_time, sc.aux_detector.threshold)}.items():
                r = scoring.residuals(res, robot, kind)
                for i in range(r.shape[1]):
                    series[f"{robot}.{kind}[{i + 1}]"] = r[keep, i]
                stats = scoring.statistics(t, r, arm, cfg)
                mon_from, clean_until, monitored = scoring.window(t, arm, onset, cfg)
                attacked = onset if run["attack"] != "none" and robot == run["robot"] else None
                sc_ = scoring.score(t, stats, scoring.thresholds(r.shape[1], thr, cfg), mon_from, clean_until,
                                    attacked, cfg)
                row[f"{kind}_monitored_s"] = monitored
                row.update({f"{kind}_{k}": v for k, v in sc_.items()})
            rows.append(row)
        return rows, series
    except (FormationError, ValueError, OSError) as exc:
        return [{**head, "robot": None, "status": "error", "error": f"{type(exc).__name__}: {exc}"}], None


class Progress:
    """count, rate and time left on stderr: one updating line on a terminal, else a line every
    ``every`` seconds."""

    def __init__(self, total: int, done: int, stream=None, every: float = 10.0):
        self.total, self.done, self.new, self.t0 = total, done, 0, time.monotonic()
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.every, self.last = every, 0.0

    def update(self, n: int = 1, final: bool = False):
        self.done += n
        self.new += n
        now = time.monotonic()
        if not final and not self.tty and now - self.last < self.every:
            return
        self.last = now
        rate = self.new / max(now - self.t0, 1e-9)
        left = (self.total - self.done) / rate if rate > 0 else float("inf")
        eta = "?" if not np.isfinite(left) else f"{int(left // 60)}:{int(left % 60):02d}"
        width = 30
        bar = "#" * int(width * self.done / max(self.total, 1))
        line = f"[{bar:<{width}}] {self.done}/{self.total} runs, {rate:.2f} runs/s, {eta} left"
        self.stream.write(("\r" + line + ("\n" if final else "")) if self.tty else line + "\n")
        self.stream.flush()


def _write(out: Path, rid: str, rows, series):
    import pyarrow as pa
    import pyarrow.parquet as pq

    if series is not None:
        tmp = out / "series" / f".{rid}.tmp"
        pq.write_table(pa.table(series), tmp, compression="zstd")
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


def _client(workers: int, scheduler: str | None):
    from distributed import Client, LocalCluster

    for name in ("distributed", "distributed.scheduler", "distributed.core"):
        logging.getLogger(name).setLevel(logging.WARNING)
    logging.getLogger("distributed.nanny").setLevel(logging.ERROR)  # "still alive ... killing" at close
    if scheduler:
        return Client(scheduler, timeout="30s"), None
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def run_campaign(c: Campaign, out, workers: int = 2, scheduler: str | None = None, fmu_dir=None,
                 retry_failed: bool = False, progress: bool = True) -> dict:
    """Run what is missing from ``out``'s table; returns the totals (also in campaign.json)."""
    from distributed import as_completed

    from .runner import ensure_fmus

    out = Path(out)
    for d in ("table", "series"):
        (out / d).mkdir(parents=True, exist_ok=True)
    (out / "campaign.toml").write_text(c.text)
    fmu_dir = str(ensure_fmus(fmu_dir))  # built once here, not by every worker
    done = finished(out, retry_failed)
    todo = [r for r in c.runs if run_id(c, r) not in done]
    bar = Progress(len(c.runs), len(c.runs) - len(todo)) if progress else None
    t0, ran, failed = time.monotonic(), 0, 0
    client, cluster = _client(workers, scheduler) if todo else (None, None)
    try:
        if client is None:
            return _finish(c, out, ran, failed, t0, workers, scheduler)
        n_workers = max(1, len(client.scheduler_info().get("workers", {})) or workers)
        queue = iter(todo)
        pending = as_completed()
        for run in (next(queue, None) for _ in range(IN_FLIGHT_PER_WORKER * n_workers)):
            if run is not None:
                pending.add(client.submit(run_one, c, run, fmu_dir, key=f"run-{run_id(c, run)}", retries=2))
        for fut in pending:
            rid = fut.key[4:]
            try:
                rows, series = fut.result()
            except Exception as exc:  # the task itself failed (its workers died, retries spent)
                run = next(r for r in c.runs if run_id(c, r) == rid)
                rows, series = [{**row_head(rid, run), "robot": None, "status": "error",
                                 "error": f"{type(exc).__name__}: {exc}"}], None
            _write(out, rid, rows, series)
            fut.release()
            ran += 1
            failed += rows[0]["status"] != "ok"
            if bar:
                bar.update()
            nxt = next(queue, None)
            if nxt is not None:
                pending.add(client.submit(run_one, c, nxt, fmu_dir, key=f"run-{run_id(c, nxt)}", retries=2))
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        if bar:
            bar.update(0, final=True)
    return _finish(c, out, ran, failed, t0, workers, scheduler)


def _finish(c, out, ran, failed, t0, workers, scheduler) -> dict:
    import pyarrow.parquet as pq

    table = read_table(out)
    pq.write_table(table, out / "runs.parquet")
    totals = {"campaign": c.name, "runs": len(c.runs), "ran_now": ran, "failed_now": failed,
              "in_table": len(finished(out)), "rows": table.num_rows, "wall_time_s": round(time.monotonic() - t0, 3),
              "workers": workers if scheduler is None else scheduler}
    (out / "campaign.json").write_text(json.dumps(totals, indent=2) + "\n")
    return totals
