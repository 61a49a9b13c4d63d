"""Campaigns on Dask (orchestrator.campaign.plan, campaign_run, campaign_report): a local cluster,
a cluster of separate `dask scheduler` / `dask worker` processes on loopback, a worker killed
mid-campaign, Ctrl-C and a rerun; the rows against single runs of the same scenarios."""

import json
import os
import re
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from orchestrator.campaign import dispatch
from orchestrator.campaign.execute import finished, read_table, run_campaign
from orchestrator.campaign.plan import load_campaign
from orchestrator.run.runner import run_scenario
from tests.helpers import free_port

pytestmark = pytest.mark.cosim
ROOT = Path(__file__).resolve().parents[2]

# the shipped deviations at noise level 1, from the shipped campaign (written once)
NOISE = "[campaign.noise]\n" + "\n".join(f"{k} = {v}" for k, v in tomllib.loads(
    (ROOT / "orchestrator" / "campaigns" / "detectors.toml").read_text())["campaign"]["noise"].items())

SMALL = """
[campaign]
name = "small"
scenario = "attack_free"
stop = {stop}
{noise}
[sweep]
attack = ["none", "fdi", "covert"]
robot = ["f1"]
onset = [12.5]
noise = [0.0, 1.0]
seed = {{range = [0, {seeds}]}}
[calibration]
runs = 2
"""


def campaign_file(tmp_path, stop=14.0, seeds=3):
    f = tmp_path / "small.toml"
    f.write_text(SMALL.format(stop=stop, seeds=seeds, noise=NOISE))
    return f


def _cluster(n_workers, env, scheduler_file):
    """The recipe of docs/how-to/cluster.md: a scheduler that writes its address into a file, workers that read
    it (separate processes)."""
    port = free_port()
    sched = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                              "--port", str(port), "--no-dashboard", "--scheduler-file", str(scheduler_file)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, start_new_session=True)
    deadline = time.monotonic() + 60
    while not scheduler_file.is_file() and time.monotonic() < deadline:
        time.sleep(0.1)
    workers = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file",
                                 str(scheduler_file), "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                                 "--host", "127.0.0.1"],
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


def test_local_and_external_clusters_give_the_same_table_and_rows_equal_single_runs(fmu_dir, tmp_path,
                                                                                     monkeypatch):
    c = load_campaign(campaign_file(tmp_path))
    assert len(c.runs) == 3 * 1 + 3 * 3  # noise-free: one run per attack (the seed changes nothing)
    monkeypatch.setattr(dispatch, "TASK_TARGET_S", 0.0)  # one run per task
    local = run_campaign(c, tmp_path / "local", workers=2, fmu_dir=fmu_dir, progress=False)
    assert local["in_table"] == 12 and local["rows"] == 36 and local["failed_now"] == 0
    assert local["tasks"] == 12 + len(c.calibration_runs)
    t_local = read_table(tmp_path / "local")
    # the same campaign on a cluster of separate processes, its runs in batches: the same table
    monkeypatch.setattr(dispatch, "TASK_TARGET_S", 1e6)  # as many as the runs left allow
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    addr, sched, workers = _cluster(2, env, tmp_path / "scheduler.json")
    try:  # the FMUs in a folder every worker reads (the recipe's shared --fmus)
        ext = run_campaign(c, tmp_path / "ext", scheduler_file=str(tmp_path / "scheduler.json"), fmu_dir=fmu_dir,
                           progress=False)
    finally:
        _stop(*workers, sched)
    assert ext["in_table"] == 12
    # the calibration runs one per task (nothing measured yet); the 12 scored runs in 9 tasks
    # (runs left // (2 x 2 workers): 3, 2, then one each)
    assert ext["tasks"] == len(c.calibration_runs) + 9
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
    addr, sched, workers = _cluster(2, env, tmp_path / "scheduler.json")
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
    errors = [r["error"] for r in t.to_pylist() if r["status"] != "ok"]
    assert totals["failed_now"] == 0 and totals["in_table"] == len(c.runs), errors
    keys = list(zip(t.column("run_id").to_pylist(), t.column("robot").to_pylist()))
    assert len(keys) == len(set(keys)) == 3 * len(c.runs)


def test_ctrl_c_then_a_rerun_executes_only_the_missing_runs(fmu_dir, tmp_path):
    # Ctrl-C as a terminal sends it: SIGINT to the command's process group, its Dask workers too
    # (before: each worker printed its KeyboardInterrupt and CancelledError tracebacks)
    f = campaign_file(tmp_path, stop=14.0, seeds=6)
    n = len(load_campaign(f).runs)
    out = tmp_path / "c"
    cmd = [sys.executable, "-m", "orchestrator.cli", "campaign", str(f), "--out", str(out), "--workers", "2",
           "--fmus", str(fmu_dir), "--no-report"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         start_new_session=True)
    deadline = time.monotonic() + 300
    while len(list((out / "table").glob("*.parquet"))) < 3 and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err[-2000:]
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err and "Error" not in err, err[-3000:]
    assert lines[-1] == "formation: stopped by Ctrl-C (SIGINT)" and "run the same command again" in lines[-2], lines
    assert all(ln.startswith(("dashboard: ", "[")) for ln in lines[:-2]), lines  # else the progress bar alone
    assert re.search(r"^dashboard: http://\S+/status$", err, re.M), err[-2000:]  # bokeh draws it
    done = len(finished(out))
    assert 3 <= done < n
    again = subprocess.run(cmd + ["-q", "--json"], capture_output=True, text=True, env=env, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert len(again.stdout.strip().splitlines()) == 1  # --json: one object, the report's path and claims in it
    totals = json.loads(again.stdout)
    assert totals["ran_now"] == n - done and totals["in_table"] == n and totals["rows"] == 3 * n
    # nothing lost: the table and the series are those of the campaign run whole
    run_campaign(load_campaign(f), tmp_path / "whole", workers=2, fmu_dir=fmu_dir, progress=False)
    assert read_table(out).equals(read_table(tmp_path / "whole"))
    for rid in finished(out):
        assert pq.read_table(out / "series" / f"{rid}.parquet").equals(
            pq.read_table(tmp_path / "whole" / "series" / f"{rid}.parquet"))


SCORED = """
[campaign]
name = "scored"
scenario = "attack_free"
stop = 16.0
attack_free_stop = 30.0
{noise}
[sweep]
attack = ["none", "fdi", "covert"]
robot = ["f1"]
onset = [12.5]
magnitude = [0.5]
noise = [0.1, 1.0]
seed = {{range = [0, 2]}}
[calibration]
runs = 8
stop = 30.0
""".format(noise=NOISE)


@pytest.fixture(scope="module")
def scored(fmu_dir, tmp_path_factory):
    """A small campaign at a tenth of the shipped noise and at the shipped noise, with its
    report: the short version of scripts/detector_campaign.py, run by that script."""
    d = tmp_path_factory.mktemp("scored")
    (d / "scored.toml").write_text(SCORED)
    out = d / "out"
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "detector_campaign.py"), "--campaign",
                        str(d / "scored.toml"), "--out", str(out), "--fmus", str(fmu_dir), "--workers", "2"],
                       capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    lines = p.stdout.splitlines()
    assert lines[0].startswith("scored: 12 runs + 16 calibration runs") and "0 failed" in lines[0], lines
    assert lines[1] == "attack-free robot-hours per noise level: 0.1: 0.04 h, 1: 0.04 h", lines
    assert len([ln for ln in lines if ln.startswith(("obs ", "aux "))]) == 16 and lines[-1].startswith("claims: ")
    return out


def test_the_table_rescored_from_the_stored_series_is_the_table(scored):
    """runs.parquet against the series re-scored by a path of its own: the calibration models
    rebuilt from calibration/series, every row's columns recomputed and compared exactly."""
    from orchestrator.campaign import scoring
    from orchestrator.campaign.execute import calibrate_models, score_robot

    c = load_campaign(scored / "campaign.toml")
    models = calibrate_models(c, scored / "calibration")
    cfg = scoring.ScoreConfig(**c.score)
    rows = pq.read_table(scored / "runs.parquet").to_pylist()
    assert len(rows) == 3 * len(c.runs) and all(r["status"] == "ok" for r in rows)
    compared = 0
    for r in rows:
        tab = pq.read_table(scored / "series" / f"{r['run_id']}.parquet")
        run = {"attack": r["attack"], "onset": r["onset"], "robot": r["attack_robot"]}
        for kind in scoring.KINDS:
            new = score_robot(tab, r["robot"], kind, 10.0, models[r["noise"]][(r["robot"], kind)], run, cfg)
            assert {k: r[k] for k in new} == new, (r["run_id"], r["robot"], kind)
            compared += len(new)
    assert compared == len(rows) * 2 * (1 + 4 * len(scoring.DETECTORS))
    # the thesis detector scored from the series is the FMU's own detector (its alarm time in
    # the single-run summary fields of the row), wherever the FMU's alarm came after the onset
    pairs = [(r["obs_thesis_delay"], r["detection_delay"]) for r in rows if r["detection_delay"] is not None]
    pairs += [(r["aux_thesis_delay"], r["aux_detection_delay"]) for r in rows if r["aux_detection_delay"] is not None]
    assert pairs and all(a == pytest.approx(b, abs=1e-9) for a, b in pairs), pairs
    # the series start at arming: no score sees the start transient
    t = pq.read_table(scored / "series" / f"{rows[0]['run_id']}.parquet").column("time").to_numpy()
    assert t[0] == pytest.approx(10.0)
    # attack-free rows carry no attack parameters
    for r in rows:
        if r["attack"] == "none":
            assert r["onset"] is None and r["magnitude"] is None and r["attack_robot"] is None


def test_scored_detectors_no_false_alarm_and_every_attack_detected(scored):
    """At a tenth of the shipped noise and at the shipped noise: every attacked robot detected
    within the bound by every calibrated detector on its residual, and the false alarms of the
    attack-free time counted (the thesis's fixed threshold fires at the shipped noise)."""
    rows = pq.read_table(scored / "runs.parquet").to_pylist()
    target = {"fdi": "obs", "covert": "aux"}
    for r in rows:
        if r["attack"] != "none" and r["robot"] == r["attack_robot"]:
            for d in ("norm", "chi2", "cusum"):
                assert r[f"{target[r['attack']]}_{d}_detected"], (r["run_id"], r["attack"], d)
    rep = json.loads((scored / "report.json").read_text())
    assert rep["rescored_equal"]
    cells = {(k, e["noise"], e["detector"]): e for k, v in rep["kinds"].items() for e in v}
    assert cells[("obs", 1.0, "thesis")]["false_alarms"] > 100  # the noise alone reaches 0.01
    fa = {key: e["false_alarms"] for key, e in cells.items() if key[2] != "thesis"}
    # none at a tenth of the noise, none on the observer residual; at the shipped noise the aux
    # chi2 and CUSUM see f2's manoeuvres at 11.8 s and 29.4 s (heavy-tailed, 8 calibration
    # runs do not bound them): at most 2 each in these 0.04 h
    assert all(n == 0 for (k, lv, _), n in fa.items() if lv == 0.1 or k == "obs"), fa
    assert all(n <= 2 for n in fa.values()), fa
    for e in cells.values():  # the bound: 3.0 / T with none seen, more with some
        assert e["fa_upper95"] >= 2.99 / e["hours"] and not e["supported"]  # 0.04 h supports nothing
    assert "supported at 95 % for 0 of 16" in rep["claims"]["line"]


def test_report_figures_read_back_from_their_json(scored):
    for kind in ("obs", "aux"):
        fig = json.loads((scored / f"roc_{kind}.json").read_text())
        assert len(fig["axes"]) == 6  # 2 noise levels x (ROC, delay, magnitude)
        for ax in fig["axes"]:
            labels = [ln["label"] for ln in ax["lines"]]
            assert labels and not any(lb.startswith("_") for lb in labels[:3])  # a legend's worth of labels
        roc, delay = fig["axes"][0], fig["axes"][1]
        assert {"norm", "chi2", "cusum", "thesis threshold", "claim 1/h", "design 0.05/h"} <= {
            ln["label"] for ln in roc["lines"]}
        assert {"norm: design threshold", "chi2: design threshold"} <= {ln["label"] for ln in roc["lines"]}
        claim = next(ln for ln in roc["lines"] if ln["label"] == "claim 1/h")
        assert claim["x"] == [1.0, 1.0]
        assert all(ax["xlabel"].startswith("false alarms per hour") for ax in (roc, delay))
        assert "delay" in delay["ylabel"]
    for name in ("roc_obs.png", "roc_obs.svg", "roc_aux.png", "roc_aux.svg", "report.md", "thresholds.json"):
        assert (scored / name).stat().st_size > 500


def test_changed_score_settings_rescore_the_table_without_a_rerun(scored, fmu_dir, tmp_path):
    """A rerun with other [score] settings runs no co-simulation: every row is re-scored from
    its series under the new settings (its score_key changes), and matches a fresh score."""
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(scored, out)
    old = {(r["run_id"], r["robot"]): r for r in pq.read_table(out / "runs.parquet").to_pylist()}
    f = tmp_path / "scored.toml"
    f.write_text(SCORED + "[score]\nfa_per_hour = 100.0\n")
    c = load_campaign(f)
    totals = run_campaign(c, out, workers=1, fmu_dir=fmu_dir, progress=False)
    assert totals["ran_now"] == 0 and totals["rescored_now"] == len(c.runs)
    new = {(r["run_id"], r["robot"]): r for r in pq.read_table(out / "runs.parquet").to_pylist()}
    assert new.keys() == old.keys()
    for k, r in new.items():
        assert r["score_key"] != old[k]["score_key"]
        assert r["aux_cusum_threshold"] < old[k]["aux_cusum_threshold"]  # 100/h: a lower threshold
        assert r["obs_thesis_threshold"] == old[k]["obs_thesis_threshold"]
    again = run_campaign(c, out, workers=1, fmu_dir=fmu_dir, progress=False)
    assert again["rescored_now"] == 0


def test_an_unreachable_scheduler_is_one_line_within_the_connect_timeout(tmp_path):
    import socket

    with socket.socket() as sock:  # a port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    base = [sys.executable, "-m", "orchestrator.cli", "campaign", "detectors", "--out", str(tmp_path / "c")]
    t0 = time.monotonic()
    p = subprocess.run(base + ["--scheduler", f"tcp://127.0.0.1:{port}", "--connect-timeout", "2"],
                       capture_output=True, text=True, env=env, timeout=300)
    err = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(err) == 1 and "Traceback" not in p.stderr, p.stderr[-2000:]
    assert f"--scheduler tcp://127.0.0.1:{port}: no Dask scheduler answered within 2 s" in err[0], err
    assert time.monotonic() - t0 < 60
    p = subprocess.run(base + ["--scheduler-file", str(tmp_path / "none.json")], capture_output=True, text=True,
                       env=env, timeout=300)
    assert p.returncode == 2 and p.stderr.strip().splitlines() == [
        f"formation: error: --scheduler-file {tmp_path / 'none.json'}: no such file "
        "(dask scheduler --scheduler-file writes it)"], p.stderr

