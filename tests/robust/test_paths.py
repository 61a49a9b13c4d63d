"""A system, scenario or campaign file writes only inside the run's output folder and reads
only from its own folder: every other path is one line naming the file and the option, exit
2, and the file it named is left alone (issue 42). Through the real CLI, but for the Python
API's own folder (the current directory)."""

import pytest

from bridges.common import free_port
from tests.helpers import start_server, stop_server
from tests.robust.bad_inputs import BAD_PATHS, CAN, ZENOH, bad_path_files, remote_ssp
from tests.robust.test_bad_input import formation, one_line_exit_2

pytestmark = pytest.mark.robust


def _untouched(tmp_path):
    assert (tmp_path / "victim.txt").read_text() == "mine\n"
    assert sorted(p.name for p in tmp_path.rglob("victim*")) == ["victim.txt"]


def test_an_ssp_naming_a_file_out_of_bounds_is_refused_by_validate_run_and_campaign(tmp_path, fmu_dir):
    ssps = bad_path_files(tmp_path, fmu_dir)
    out = tmp_path / "elsewhere" / "out"
    for case, ssp in ssps.items():
        where = f"{ssp.name}!SystemStructure.ssd: component 'cart' {BAD_PATHS[case][1]}"
        for cmd in (["validate", str(ssp)], ["run", str(ssp), "--out", str(out)]):
            one_line_exit_2(formation(*cmd), ":", where)
        _untouched(tmp_path)
    assert not (tmp_path / "elsewhere").exists()
    # a campaign whose scenario is such an SSP: the same line, before any run
    for case in ("zenoh log= absolute", "zenoh config= a symlink out of the folder"):
        camp = tmp_path / "camp.toml"
        camp.write_text(f'[campaign]\nscenario = "{ssps[case]}"\n')
        one_line_exit_2(formation("campaign", str(camp), "--out", str(tmp_path / "c")), BAD_PATHS[case][1],
                        f"{ssps[case].name}!SystemStructure.ssd: component 'cart'")
    _untouched(tmp_path)
    assert not (tmp_path / "c").exists()


def test_a_scenario_file_names_its_files_by_the_same_rule(tmp_path, fmu_dir):
    (tmp_path / "victim.txt").write_text("mine\n")
    (tmp_path / "s").mkdir()
    cases = {"log": f'log = "{tmp_path / "victim.txt"}"', "config": 'config = "../victim.txt"',
             "bus.config": 'bus = { config = "../victim.txt" }'}
    for key, line in cases.items():
        f = tmp_path / "s" / "sc.toml"
        transport = "can" if key == "bus.config" else "zenoh"
        comp = "f1.ctrl" if key == "bus.config" else "leader.ctrl"
        f.write_text(f'[run]\nstop = 0.5\n[remote."{comp}"]\ntransport = "{transport}"\n{line}\n')
        for cmd in (["validate", "--fmus", str(fmu_dir), str(f)],
                    ["run", str(f), "--out", str(tmp_path / "o"), "--fmus", str(fmu_dir)]):
            one_line_exit_2(formation(*cmd), "sc.toml", f'[remote."{comp}"] {key}:')
    _untouched(tmp_path)
    assert not (tmp_path / "o").exists()


def test_a_relative_path_is_written_inside_the_run_folder_and_listed_by_validate(tmp_path, fmu_dir):
    port = free_port()
    good = remote_ssp(tmp_path / "zgood.ssp", fmu_dir, {"transport": "zenoh", "connect": f"tcp/127.0.0.1:{port}",
                                                       "start_timeout": "30", "log": "logs/cart.csv"})
    out = tmp_path / "elsewhere" / "out"
    v = formation("validate", str(good), "--out", str(out))
    assert v.returncode == 0 and f"  writes {out / 'zgood' / 'logs' / 'cart.csv'} (log of remote cart)" in v.stdout, \
        v.stdout + v.stderr
    assert f"  writes {out / 'zgood' / 'results.csv'} (the results" in v.stdout
    server = start_server(["--zenoh", "--listen", f"tcp/127.0.0.1:{port}", "--system", "s", "--fmus", str(fmu_dir),
                           "cart=ReferenceCart"])
    try:
        p = formation("run", str(good), "--out", str(out), "--stop", "0.5", "--no-figures")
    finally:
        stop_server(server)
    assert p.returncode == 0, p.stdout + p.stderr
    log = out / "zgood" / "logs" / "cart.csv"
    assert log.read_text().startswith("wall_time,direction,component,kind,seq,step,t,values\n")
    assert sorted(q.name for q in tmp_path.rglob("*.csv")) == ["cart.csv", "results.csv"]
    # CAN: no node answers (exit 1), the frames sent are in the run's folder with its results
    can = remote_ssp(tmp_path / "cgood.ssp", fmu_dir, {**CAN, "channel": f"good{port}", "start_timeout": "0.3",
                                                      "record": "frames/cart.log"})
    p = formation("run", str(can), "--out", str(out), "--stop", "0.5", "--no-figures")
    assert p.returncode == 1 and "never answered reset" in p.stdout, p.stdout + p.stderr
    assert (out / "cgood" / "frames" / "cart.log").is_file() and (out / "cgood" / "summary.json").is_file()
    # a campaign's runs write no file of their own
    camp = tmp_path / "camp.toml"
    camp.write_text(f'[campaign]\nscenario = "{good}"\n')
    one_line_exit_2(formation("campaign", str(camp), "--out", str(tmp_path / "c")), "kept in memory",
                    "zgood.ssp!SystemStructure.ssd: component 'cart' remote annotation log")


def test_the_api_without_an_output_folder_writes_in_the_current_directory(tmp_path, fmu_dir, monkeypatch):
    from cosim_core.errors import ScenarioError
    from orchestrator.model.scenario import load_scenario
    from orchestrator.run.build import prepare
    from orchestrator.run.paths import place_files
    from orchestrator.run.runner import run_in_memory

    (tmp_path / "outside").mkdir()
    here = tmp_path / "here"
    here.mkdir()
    (here / "link").symlink_to(tmp_path / "outside", target_is_directory=True)
    monkeypatch.chdir(here)
    ssp = remote_ssp(tmp_path / "z.ssp", fmu_dir, {**ZENOH, "log": "link/victim.txt"})
    with pytest.raises(ScenarioError, match=r"z.ssp!SystemStructure.ssd: component 'cart' remote annotation log: "
                                            r"'link/victim.txt' leads out of the current directory \(through a "
                                            r"symbolic link\)"):
        run_in_memory(load_scenario(ssp))
    assert not list((tmp_path / "outside").iterdir())
    sc = load_scenario(remote_ssp(tmp_path / "z2.ssp", fmu_dir, {**ZENOH, "log": "logs/cart.csv"}))
    system, _, _ = prepare(sc, None)
    (placed,) = place_files(sc, system)
    assert system.components["cart"].remote["log"] == str(here / "logs" / "cart.csv") and (here / "logs").is_dir()
    assert placed.option == "log" and placed.component == "cart"
    # paths given in Python are the programmer's: taken as given
    sc = load_scenario(tmp_path / "z.ssp").replace(remote={"cart": {**ZENOH, "log": str(tmp_path / "mine.csv")}})
    system, _, _ = prepare(sc, None)
    assert place_files(sc, system) == [] and system.components["cart"].remote["log"] == str(tmp_path / "mine.csv")
