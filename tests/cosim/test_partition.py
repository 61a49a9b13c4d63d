"""A formation run as partitions of whole robots in worker processes gives the results of the
single-process run bit for bit; failures and interrupts in a partitioned run keep what was
computed."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from cosim_core.partition import waves
from orchestrator.model.scenario import load_scenario
from orchestrator.run.runner import partitions, run_scenario, scenario_system
from tests.helpers import last_time, load_results

SCENARIO = """
name = "{name}"
[formation]
robots = 7
topology = "tree"
branching = 2
[run]
stop = {stop}
processes = {processes}
[[attack]]
robot = "f4"
type = "covert"
onset = 1.0
offset = [{offset}, -0.5]
"""


def scenario(tmp_path, name, processes, stop=3.0, offset=0.5):
    f = tmp_path / f"{name}.toml"
    f.write_text(SCENARIO.format(name=name, processes=processes, stop=stop, offset=offset))
    return load_scenario(f)


def test_partitions_keep_subtrees_together_and_waves_wait_only_for_their_roots(fmu_dir, tmp_path):
    system, _ = scenario_system(scenario(tmp_path, "p", 2), fmu_dir)
    groups = partitions(system, 2)
    assert sorted(c for g in groups for c in g) == sorted(system.components)
    robots = [{c.split(".")[0] for c in g if c != "cart"} for g in groups]
    assert robots == [{"leader", "f1", "f3", "f4"}, {"f2", "f5", "f6"}]  # depth first: f1's subtree, f2's
    from cosim_core.master import Master
    from cosim_core.partition import _Proxy

    m = Master(system, {n: _Proxy(n, s.source) for n, s in system.components.items()}, 0.01, record=[])
    part_of = [0 if n in groups[0] else 1 for n in m.names]
    w = waves(m.schedule, part_of)
    assert sum(len(x) for x in w) == len(m.stages) and len(w) == 2
    assert {m.names[ci].split(".")[0] for ci in w[0]} == {"leader"}  # f2 waits for its leader only


@pytest.mark.parametrize("processes", [2, 3])
def test_partitioned_run_equals_single_process_bit_for_bit(processes, fmu_dir, tmp_path):
    one = run_scenario(scenario(tmp_path, "one", 1), tmp_path / "one", fmu_dir, make_figures=False)
    many = run_scenario(scenario(tmp_path, "many", processes), tmp_path / "many", fmu_dir, make_figures=False)
    assert one.result.columns == many.result.columns and one.result.data.shape == many.result.data.shape
    assert np.array_equal(one.result.data, many.result.data)
    # and as written: results.csv the same bytes
    assert (tmp_path / "one" / "results.csv").read_bytes() == (tmp_path / "many" / "results.csv").read_bytes()
    assert many.result.stats["processes"] == processes
    assert json.loads((tmp_path / "many" / "metadata.json").read_text())["processes"] == processes
    assert many.summary["robots"]["f4"]["aux_alarm_time"] == one.summary["robots"]["f4"]["aux_alarm_time"]


def test_a_component_failing_in_a_worker_ends_the_run_with_its_error_and_the_rows_kept(fmu_dir, tmp_path):
    from cosim_core.errors import FormationError
    from cosim_core.ssp import write_ssp

    system, _ = scenario_system(scenario(tmp_path, "p", 1), fmu_dir)
    system.components["f4.attacker"].parameters["attack.offset_v"] = 1e300  # the plant's state overflows
    write_ssp(system, tmp_path / "bad.ssp", {"stop": 3.0, "step": 0.01})
    rows = {}
    for processes in (1, 2):
        f = tmp_path / f"bad{processes}.toml"
        f.write_text(f'system = "bad.ssp"\n[run]\nprocesses = {processes}\n')
        with pytest.raises(FormationError) as info:
            run_scenario(load_scenario(f), tmp_path / f"bad{processes}", fmu_dir, make_figures=False)
        msg = str(info.value)
        assert "component 'f4." in msg and "not finite" in msg, msg
        assert json.loads((tmp_path / f"bad{processes}" / "metadata.json").read_text())["status"] == "error"
        rows[processes] = load_results(tmp_path / f"bad{processes}" / "results.csv")[2]
    assert 0.9 < rows[2][-1, 0] < 1.1  # up to the failure at the onset (1 s)
    n = min(len(rows[1]), len(rows[2]))
    assert n > 10 and np.array_equal(rows[1][:n], rows[2][:n])


def test_sigint_stops_every_worker_and_keeps_the_results(fmu_dir, tmp_path):
    f = tmp_path / "long.toml"
    f.write_text(SCENARIO.format(name="long", processes=2, stop=150.0, offset=0.5))
    p = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", str(f), "--out", str(tmp_path / "out"),
                          "--fmus", str(fmu_dir)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)  # its workers are in its session: counted below, no one else's
    # mid-run: the partial results on disk past t = 1 s (observed, whatever the machine's speed)
    deadline = time.monotonic() + 300
    while last_time(tmp_path / "out", ".long.partial-*/results.csv") < 1.0:
        assert time.monotonic() < deadline and p.poll() is None, "the run did not reach t = 1 s within 300 s"
        time.sleep(0.1)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, (out, err)
    meta = json.loads((tmp_path / "out" / "long" / "metadata.json").read_text())
    assert meta["status"] == "interrupted"
    _, c, _ = load_results(tmp_path / "out" / "long" / "results.csv")
    assert 0.5 < c["time"][-1] < 150.0
    # no worker left behind
    ps = subprocess.run(["ps", "-s", str(p.pid), "-o", "pid=,stat=,args="], capture_output=True, text=True)
    left = [ln for ln in ps.stdout.splitlines() if ln.split()[1][0] != "Z"]  # exited, not yet reaped by init: gone
    assert not left, left
