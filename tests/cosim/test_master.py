"""The master on its own: same results as the direct path, orderings, SSP round trip,
checks of a system, failures that leave results on disk."""

import json
import math

import numpy as np
import pytest

from cosim_core.component import LocalFMU
from cosim_core.errors import (
    AlgebraicLoopError,
    ComponentError,
    RunInterrupted,
    ScenarioError,
    SystemDescriptionError,
)
from cosim_core.master import Master
from cosim_core.ssp import read_ssp, write_ssp
from cosim_core.system import System
from formation_law.direct import DirectFormation
from formation_law.params import AttackParams
from orchestrator.cli import main
from orchestrator.model.formation import formation_system, tree_depth, tree_parents
from orchestrator.model.scenario import load_scenario, resolve
from orchestrator.run.runner import run_scenario

REC = [(f"{r}.plant", v) for r in ("leader", "f1", "f2") for v in ("pose.x", "pose.y", "pose.theta", "vel.v")]


def covert_system(fmu_dir):
    s = formation_system(tree_parents(3), fmu_dir)
    s.components["f1.attacker"].parameters.update({"attack.mode": 2, "attack.onset": 5.0, "attack.duration": 2.0,
                                                   "attack.offset_v": 0.5, "attack.offset_w": -0.5,
                                                   "attack.sensor_onset": 5.0})
    return s


def run(system, stop=12.0, ordering="jacobi", record=REC):
    comps = {n: LocalFMU(n, c.source) for n, c in system.components.items()}
    m = Master(system, comps, 0.01, 0.0, stop, ordering=ordering, record=record)
    m.setup()
    res = m.run()
    m.terminate()
    return res


def test_cosim_equals_direct_python_bit_for_bit(fmu_dir):
    res = run(covert_system(fmu_dir))
    assert res.error is None
    d = DirectFormation([-1, 0, 1], {1: AttackParams(mode=2, onset=5.0, duration=2.0, offset_v=0.5, offset_w=-0.5,
                                                     sensor_onset=5.0)})
    rows = []
    for k in range(1201):
        rows.append([x for rb in d.robots for x in rb.x[:4]])
        d.step(k * 0.01, 0.01)
    assert np.array_equal(res.data[:, 1:], np.array(rows))


def test_feedthrough_stages_visit_each_controller_once(fmu_dir):
    s = formation_system(tree_parents(3), fmu_dir)
    comps = {n: LocalFMU(n, c.source) for n, c in s.components.items()}
    m = Master(s, comps, 0.01, record=[(r + ".ctrl", "residual.norm") for r in ("leader", "f1", "f2")])
    stages = [m.names[i] for i in m.stages]
    for r in ("leader", "f1", "f2"):
        assert stages.count(f"{r}.ctrl") == 1, stages
        # the controller's torque needs the attacker's sensor output, the plant's acceleration
        # the attacker's torque: a variable-level order visits attacker and plant twice
        assert stages.index(f"{r}.attacker") < stages.index(f"{r}.ctrl") < len(stages) - 1 - \
            stages[::-1].index(f"{r}.attacker")


def test_gauss_seidel_close_to_jacobi(fmu_dir):
    a = run(covert_system(fmu_dir))
    b = run(covert_system(fmu_dir), ordering="gauss-seidel")
    assert b.error is None
    assert not np.array_equal(a.data, b.data)
    pos = [j for j, (c, v) in enumerate(REC, start=1) if v in ("pose.x", "pose.y")]
    late = a.time >= 3.0
    diff = np.abs(a.data - b.data)
    # a sequential master feeds some components inputs from t_k+1 (the signal-flow order opens
    # each robot's loop at its plant: observer and controller read the sensors of t_k+1): the
    # initial transient differs by up to 0.3 m (f2), the formation does not
    assert diff[:, pos].max() < 0.5, diff[:, pos].max()
    assert diff[late, 1:].max() < 0.1, diff[late, 1:].max()


def test_ssp_round_trip_runs_identically(fmu_dir, tmp_path):
    s = covert_system(fmu_dir)
    for path in (tmp_path / "f.ssp", tmp_path / "f.ssd"):
        write_ssp(s, path, {"stop": 12.0, "step": 0.01})
        back, exp = read_ssp(path)
        assert exp == {"start": 0.0, "stop": 12.0, "step": 0.01}
        assert list(back.components) == list(s.components) and back.connections == s.connections
        assert back.components["f1.attacker"].parameters["attack.mode"] == 2
        assert np.array_equal(run(back).data, run(s).data)


def test_connection_errors_name_what_and_where(fmu_dir):
    s = formation_system(tree_parents(2), fmu_dir)
    s.connect(("leader.plant", "pose.z"), ("f1.ctrl", "y.L"))
    comps = {n: LocalFMU(n, c.source) for n, c in s.components.items()}
    with pytest.raises(SystemDescriptionError, match=r'"leader.plant"."pose.z".*no output named .pose.z. in '
                                                     r'leader.plant \(outputs: pose.x, pose.y'):
        Master(s, comps, 0.01)
    s.connections.pop()
    s.connect(("leader.plant", "pose.x"), ("f1.ctrl", "y.L"))
    with pytest.raises(SystemDescriptionError, match="input already driven by"):
        Master(s, comps, 0.01)
    s.connections.pop()
    s.components["f1.ctrl"].parameters["gain.k9"] = 1.0
    with pytest.raises(SystemDescriptionError, match="component 'f1.ctrl': no parameter named 'gain.k9'"):
        Master(s, comps, 0.01)


def test_algebraic_loop_detected(fmu_dir):
    # attacker: tau_out depends on tau_in; wiring tau_out back to tau_in is a loop
    s = System("loop", {}, [])
    s.add("a", str(fmu_dir / "Attacker.fmu"))
    s.connect(("a", "tau_out.tau_v"), ("a", "tau_in.tau_v"))
    comps = {"a": LocalFMU("a", s.components["a"].source)}
    with pytest.raises(AlgebraicLoopError, match=r'algebraic loop.*"a"."tau_out.tau_v" -> "a"."tau_out.tau_v"'):
        Master(s, comps, 0.01)


def test_bad_scenario_files_get_one_clear_error(tmp_path, capsys):
    cases = {
        "unknown_key.toml": ("[run]\nstep = 0.01\nspeed = 3\n", "[run] unknown key 'speed'"),
        "bad_type.toml": ('[run]\nstop = "long"\n', "[run] stop: expected a number, got str"),
        "bad_attack.toml": ('[[attack]]\nrobot = "f1"\ntype = "jam"\nonset = 1\n', "type must be one of"),
        "bad_toml.toml": ("[run\n", "not valid TOML"),
        "bad_robot.toml": ('[[attack]]\nrobot = "f9"\ntype = "fdi"\nonset = 1\n', "robot 'f9' has no attacker"),
    }
    for fname, (text, msg) in cases.items():
        p = tmp_path / fname
        p.write_text(text)
        assert main(["validate", str(p)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and fname in err[0] and msg in err[0], err
    assert main(["run", "no_such_scenario", "--out", str(tmp_path)]) == 2
    assert "no scenario named 'no_such_scenario'" in capsys.readouterr().err


def test_divergent_chain_fails_clearly_and_keeps_results(tmp_path, fmu_dir, capsys):
    # NOTES: the separation-bearing law amplifies angular motion down a chain; 10 robots diverge
    sc = tmp_path / "chain10.toml"
    sc.write_text('name = "chain10"\n[formation]\nrobots = 10\ntopology = "chain"\nmax_amplification = 1000\n'
                  '[run]\nstop = 5.0\nrecord_interval = 0.01\n')  # a chain that is refused unless told to study it
    assert main(["run", str(sc), "--out", str(tmp_path / "out"), "--fmus", str(fmu_dir)]) == 1
    out = capsys.readouterr().out
    assert "chain10: FAILED: component" in out and "not finite" in out and "diverged" in out
    d = tmp_path / "out" / "chain10"
    meta = json.loads((d / "metadata.json").read_text())
    assert meta["status"] == "error" and "diverged" in meta["error"]
    data = np.loadtxt(d / "results.csv", delimiter=",", skiprows=1)
    assert 0.02 < data[-1, 0] < 1.0 and np.isfinite(data[:-1]).all()


def test_interrupted_run_keeps_results(tmp_path, fmu_dir):
    sc = load_scenario(resolve("paper2_covert2"))
    sc = sc.replace(run={"stop": 20.0})

    def progress(k, n):
        if k >= 500:
            raise KeyboardInterrupt

    with pytest.raises(RunInterrupted, match="stopped by the user at t=5"):
        run_scenario(sc, tmp_path / "o", fmu_dir, progress=progress)
    data = np.loadtxt(tmp_path / "o" / "results.csv", delimiter=",", skiprows=1)
    assert data[-1, 0] == pytest.approx(5.0, abs=0.06)
    assert json.loads((tmp_path / "o" / "metadata.json").read_text())["status"] == "interrupted"


def test_interrupt_while_drawing_keeps_results_and_stops(tmp_path, fmu_dir, monkeypatch):
    """Ctrl-C after the run, while the figures are drawn: the results are published complete,
    the interrupt is not swallowed (the CLI exits 130, not "ok")."""
    from dataclasses import replace

    import orchestrator.run.runner as runner
    from orchestrator.run import profile

    def drawing_interrupted(*args):
        raise RunInterrupted("stopped by Ctrl-C (SIGINT)")

    monkeypatch.setattr(profile, "FORMATION", replace(profile.FORMATION, figures=drawing_interrupted))
    sc = load_scenario(resolve("attack_free"))
    sc = sc.replace(run={"stop": 2.0})
    with pytest.raises(RunInterrupted, match="while drawing the figures"):
        run_scenario(sc, tmp_path / "o", fmu_dir)
    oc = runner.run(sc, tmp_path / "o", fmu_dir)  # the run, its error in the outcome: nothing raised
    assert isinstance(oc.error, RunInterrupted) and oc.summary is not None and oc.system is not None
    data = np.loadtxt(tmp_path / "o" / "results.csv", delimiter=",", skiprows=1)
    assert data[-1, 0] == pytest.approx(2.0)
    assert json.loads((tmp_path / "o" / "metadata.json").read_text())["status"] == "ok"


def test_formation_trees():
    assert tree_parents(3) == [-1, 0, 1]
    assert tree_parents(5, "star") == [-1, 0, 0, 0, 0]
    p = tree_parents(100, "tree", branching=10)
    assert tree_depth(p) == 2 and p[11] == 1
    with pytest.raises(SystemDescriptionError):
        tree_parents(3, "ring")


def test_larger_formation_runs_and_converges(fmu_dir):
    # 7 robots, binary tree of depth 2, attack-free: all followers settle into formation
    s = formation_system(tree_parents(7, "tree", 2), fmu_dir)
    rec = [(f"f{i}.ctrl", "track.e_norm") for i in range(1, 7)]
    res = run(s, stop=40.0, record=rec)
    assert res.error is None
    assert res.data[-1, 1:].max() < 1e-3
    assert math.isclose(res.time[-1], 40.0)


def test_list_and_validate_shipped(capsys, fmu_dir):
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = [line.split()[0] for line in lines if line.startswith("  ")]
    assert names == ["attack_free", "paper1_case1", "paper1_case2", "paper1_case3", "paper1_case3_nomit",
                     "paper2_covert1", "paper2_covert2", "detectors", "quick"]
    assert lines[0].startswith("scenarios") and lines[8].startswith("campaigns")
    from orchestrator.model.scenario import shipped_scenarios

    assert main(["validate", "--fmus", str(fmu_dir), *map(str, shipped_scenarios())]) == 0
    with pytest.raises(ScenarioError):
        load_scenario("/nonexistent.toml")
    with pytest.raises(ComponentError):
        raise ComponentError("x", 1.0, "y")


def test_the_process_context_holds_what_runs_leave_behind_and_resets(tmp_path, fmu_dir):
    """What a process keeps between runs is in one object (cosim_core/context.py): a
    run leaves its model descriptions and extraction folders there and no callback structure
    (each is released with its instance); after reset() the same run gives the same numbers
    from fresh caches, and the folders are gone."""
    from pathlib import Path

    from cosim_core import context

    sc = load_scenario(resolve("paper2_covert1")).replace(run={"stop": 1.0})
    first = run_scenario(sc, tmp_path / "a", fmu_dir, make_figures=False)
    ctx = context.CONTEXT
    assert ctx.described and ctx.extracted and ctx.callbacks == []
    folders = ctx.folders()
    assert all(Path(d).is_dir() for d in folders)
    context.reset()
    assert not ctx.described and not ctx.extracted and ctx.entry_points is None
    assert not any(Path(d).exists() for d in folders)
    again = run_scenario(sc, tmp_path / "b", fmu_dir, make_figures=False)
    assert np.array_equal(first.result.data, again.result.data)
    assert ctx.extracted and ctx.callbacks == []
