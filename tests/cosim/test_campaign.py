"""Campaigns on Dask (orchestrator.campaign, campaign_run, campaign_report): a local cluster,
a cluster of separate `dask scheduler` / `dask worker` processes on loopback, a worker killed
mid-campaign, Ctrl-C and a rerun; the rows against single runs of the same scenarios."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from orchestrator.campaign import load_campaign
from orchestrator.campaign_run import finished, read_table, run_campaign
from orchestrator.runner import run_scenario
from tests.helpers import free_port

pytestmark = pytest.mark.cosim
ROOT = Path(__file__).resolve().parents[2]

SMALL = """
[campaign]
name = "small"
scenario = "attack_free"
stop = {stop}
[campaign.noise]
x = 0.005
y = 0.005
theta = 0.002
v = 0.005
w = 0.005
L = 0.005
psi = 0.002
tau_v = 0.05
[sweep]
attack = ["none", "fdi", "covert"]
robot = ["f1"]
onset = [12.5]
noise = [0.0, 1.0]
seed = {{range = [0, {seeds}]}}
"""


def campaign_file(tmp_path, stop=14.0, seeds=3):
    f = tmp_path / "small.toml"
    f.write_text(SMALL.format(stop=stop, seeds=seeds))
    return f


def _cluster(n_workers, env):
    port = free_port()
    sched = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                              "--port", str(port), "--no-dashboard"], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, env=env, start_new_session=True)
    workers = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", f"tcp://127.0.0.1:{port}",
                                 "--nthreads", "1", "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, start_new_session=True)
               for _ in range(n_workers)]
    from distributed import Client

    addr = f"tcp://127.0.0.1:{port}"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        try:
            with Client(addr, timeout="5s") as cl:
                if len(cl.scheduler_info()["workers"]) >= n_workers:
                    return addr, sched, workers
        except OSError:
            pass
        time.sleep(0.5)
    raise AssertionError("the dask cluster did not come up")


def _stop(*procs):
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)


def test_local_and_external_clusters_give_the_same_table_and_rows_equal_single_runs(fmu_dir, tmp_path):
    c = load_campaign(campaign_file(tmp_path))
    assert len(c.runs) == 3 * 1 + 3 * 3  # noise-free: one run per attack (the seed changes nothing)
    local = run_campaign(c, tmp_path / "local", workers=2, fmu_dir=fmu_dir, progress=False)
    assert local["in_table"] == 12 and local["rows"] == 36 and local["failed_now"] == 0
    t_local = read_table(tmp_path / "local")
    # the same campaign on a cluster of separate processes: the same table
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    addr, sched, workers = _cluster(2, env)
    try:
        ext = run_campaign(c, tmp_path / "ext", scheduler=addr, fmu_dir=fmu_dir, progress=False)
    finally:
        _stop(*workers, sched)
    assert ext["in_table"] == 12
    assert read_table(tmp_path / "ext").equals(t_local)
    for rid in finished(tmp_path / "local"):
        assert pq.read_table(tmp_path / "local" / "series" / f"{rid}.parquet").equals(
            pq.read_table(tmp_path / "ext" / "series" / f"{rid}.parquet"))
    rows = t_local.to_pylist()
    for rid in {r["run_id"] for r in rows}:  # the attacked robot: the one the scenario's summary marks attacked
        mine = [r for r in rows if r["run_id"] == rid]
        assert [r["robot"] for r in mine if r["attacked"]] == ([mine[0]["attack_robot"]] if mine[0]["attack_robot"]
                                                               else [])
    # noise-free rows: the summaries of single runs of the same scenarios
    for run in [r for r in c.runs if r["noise"] == 0]:
        one = run_scenario(c.scenario(run), tmp_path / "single", fmu_dir, make_figures=False).summary
        mine = [r for r in rows if r["attack"] == run["attack"] and r["noise"] == 0]
        assert len(mine) == 3
        for r in mine:
            for key, value in one["robots"][r["robot"]].items():
                if not isinstance(value, dict | list):
                    assert r[key] == value, (run["attack"], r["robot"], key)
    # the scores: noise-free FDI and covert detected by the norm detectors within a step or two
    f1 = {r["attack"]: r for r in rows if r["robot"] == "f1" and r["noise"] == 0}
    assert f1["fdi"]["obs_norm_detected"] and f1["fdi"]["obs_norm_delay"] <= 0.1
    assert f1["covert"]["aux_norm_detected"] and f1["covert"]["obs_norm_delay"] is None  # covert: residual silent
    assert f1["none"]["obs_norm_false_alarms"] == 0 and f1["none"]["obs_norm_delay"] is None


def test_a_worker_killed_mid_campaign_has_its_runs_retried(fmu_dir, tmp_path):
    c = load_campaign(campaign_file(tmp_path, stop=14.0, seeds=4))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    addr, sched, workers = _cluster(2, env)
    out = tmp_path / "k"
    try:
        import threading

        def killer():
            while len(list((out / "table").glob("*.parquet"))) < 3:
                time.sleep(0.05)
            os.killpg(workers[0].pid, signal.SIGKILL)  # the worker and its nanny, mid-campaign

        th = threading.Thread(target=killer, daemon=True)
        th.start()
        totals = run_campaign(c, out, scheduler=addr, fmu_dir=fmu_dir, progress=False)
        th.join(timeout=5)
    finally:
        _stop(*workers, sched)
    assert workers[0].returncode == -signal.SIGKILL
    t = read_table(out)
    assert totals["failed_now"] == 0 and totals["in_table"] == len(c.runs)
    keys = list(zip(t.column("run_id").to_pylist(), t.column("robot").to_pylist()))
    assert len(keys) == len(set(keys)) == 3 * len(c.runs)


def test_ctrl_c_then_a_rerun_executes_only_the_missing_runs(fmu_dir, tmp_path):
    f = campaign_file(tmp_path, stop=14.0, seeds=6)
    n = len(load_campaign(f).runs)
    out = tmp_path / "c"
    cmd = [sys.executable, "-m", "orchestrator.cli", "campaign", str(f), "--out", str(out), "--workers", "1",
           "--fmus", str(fmu_dir), "--no-report"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 300
    while len(list((out / "table").glob("*.parquet"))) < 3 and time.monotonic() < deadline:
        time.sleep(0.05)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err[-2000:]
    assert "Traceback" not in err and "run the same command again" in err
    done = len(finished(out))
    assert 3 <= done < n
    again = subprocess.run(cmd + ["-q"], capture_output=True, text=True, env=env, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    totals = json.loads(again.stdout.strip().splitlines()[0])
    assert totals["ran_now"] == n - done and totals["in_table"] == n and totals["rows"] == 3 * n


def test_report_sweeps_thresholds_from_the_stored_series(fmu_dir, tmp_path):
    from orchestrator.cli import main

    f = campaign_file(tmp_path, stop=14.0, seeds=2)
    out = tmp_path / "r"
    assert main(["campaign", str(f), "--out", str(out), "--fmus", str(fmu_dir), "--workers", "2", "-q"]) == 0
    rep = json.loads((out / "report.json").read_text())
    for kind in ("obs", "aux"):
        entries = {(e["noise"], e["detector"]): e for e in rep["kinds"][kind]}
        assert set(entries) == {(lv, d) for lv in (0.0, 1.0) for d in ("norm", "chi2", "cusum")}
        for e in entries.values():
            assert 0.0 <= e["auc"] <= 1.0 and e["attacked_runs"] == (1 if e["noise"] == 0 else 2)
        assert entries[(0.0, "norm")]["auc"] == 1.0  # noise-free: the thesis's detectors separate
    for name in ("roc_obs.png", "roc_obs.svg", "roc_aux.png", "roc_aux.svg", "report.md"):
        assert (out / name).stat().st_size > 1000
    # the row's norm score equals a sweep of the stored series at the row's threshold
    rows = [r for r in read_table(out).to_pylist() if r["noise"] == 1.0 and r["attack"] == "fdi"
            and r["robot"] == "f1"]
    from orchestrator import scoring

    cfg = scoring.ScoreConfig()
    for r in rows:
        s = pq.read_table(out / "series" / f"{r['run_id']}.parquet")
        t = s.column("time").to_numpy()
        res = np.column_stack([s.column(f"f1.obs[{i}]").to_numpy() for i in range(1, 6)])
        st = scoring.statistics(t, res, 10.0, cfg)
        curve = scoring.sweep([(t, st["norm"], 12.0, 12.5, 12.5, cfg.delay_bound)], [r["obs_norm_threshold"]])
        assert curve["delays"][0, 0] == pytest.approx(r["obs_norm_delay"], abs=1e-9)
