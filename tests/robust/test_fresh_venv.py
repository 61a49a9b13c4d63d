"""The README's three quick-start commands (install, the thesis, the tests), verbatim, in a
fresh virtual environment made from a copy of the repository's files (the tests with `-m unit`:
the whole suite is CI's job)."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.robust


def quick_start():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Quick start\s+```sh\n(.*?)```", text, re.S)
    assert block, "README has no Quick start sh block"
    cmds = [ln.split("  #")[0].strip() for ln in block.group(1).splitlines() if ln.strip() and not ln.startswith("#")]
    assert len(cmds) == 3, cmds
    return cmds


def test_readme_quick_start_in_a_fresh_venv(tmp_path):
    if shutil.which("git") is None:
        pytest.skip("git is needed to copy the repository's files")
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True,
                           text=True, check=True).stdout.split("\n")
    repo = tmp_path / "repo"
    for f in filter(None, files):
        if (ROOT / f).is_file():
            (repo / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, repo / f)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("FORMATION_", "VIRTUAL_ENV", "PYTHONPATH"))}
    env["FORMATION_FMU_CACHE"] = str(tmp_path / "fmu-cache")  # a fresh machine builds its FMUs
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    install_cmd, run_cmd, test_cmd = quick_start()
    inst = subprocess.run(install_cmd, shell=True, cwd=repo, env=env, capture_output=True, text=True, timeout=1500)
    assert inst.returncode == 0, inst.stdout[-3000:] + inst.stderr[-3000:]
    main = subprocess.run(run_cmd, shell=True, cwd=repo, env=env, capture_output=True, text=True, timeout=1500)
    assert main.returncode == 0, main.stdout[-3000:] + main.stderr[-3000:]
    lines = main.stdout.splitlines()
    assert sum(": ok in " in ln for ln in lines) == 7 and lines[-1] == "report: out/report.md", main.stdout[-3000:]
    assert "paper2_covert2: ok" in main.stdout and "aux alarms: f1 80.04" in main.stdout
    assert (repo / "out" / "report.md").stat().st_size > 1000
    assert (repo / ".venv" / "bin" / "formation").is_file()
    # a Dask scheduler that is not there: one line, exit 2, within the connect timeout
    sched = subprocess.run(".venv/bin/formation campaign detectors --out c --scheduler tcp://127.0.0.1:9 "
                           "--connect-timeout 3", shell=True, cwd=repo, env=env, capture_output=True, text=True,
                           timeout=120)
    err = sched.stderr.strip().splitlines()
    assert sched.returncode == 2 and len(err) == 1 and "127.0.0.1:9" in err[0], sched.stderr[-3000:]
    tests = subprocess.run(test_cmd + " -m unit -p no:cacheprovider", shell=True, cwd=repo, env=env,
                           capture_output=True, text=True, timeout=1500)
    assert tests.returncode == 0, tests.stdout[-3000:] + tests.stderr[-3000:]
    assert re.search(r"\d+ passed", tests.stdout) and " failed" not in tests.stdout


def test_core_install_runs_scenarios_and_names_the_extra_a_transport_needs(tmp_path, fmu_dir):
    """`pip install .` alone (no extras): co-simulation works; CAN and Zenoh say what to install.
    The FMUs it built in its own venv are byte for byte those of the tests' environment."""
    venv = tmp_path / "core"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    pip = subprocess.run([str(venv / "bin" / "pip"), "install", "-q", str(ROOT)], capture_output=True, text=True,
                         timeout=1500)
    assert pip.returncode == 0, pip.stderr[-3000:]
    py = str(venv / "bin" / "python")
    has = subprocess.run([py, "-c", "import importlib.util as u; print([m for m in ('can', 'zenoh', 'distributed') "
                                    "if u.find_spec(m)])"], capture_output=True, text=True, timeout=120)
    assert has.stdout.strip() == "[]", has.stdout  # the extras are not there
    env = {k: v for k, v in os.environ.items() if not k.startswith(("FORMATION_", "VIRTUAL_ENV", "PYTHONPATH"))}
    env["FORMATION_FMU_CACHE"] = str(tmp_path / "fmu-cache")
    fm = str(venv / "bin" / "formation")
    ok = subprocess.run([fm, "run", "paper2_covert2", "--stop", "2", "--out", str(tmp_path / "o")], capture_output=True,
                        text=True, env=env, timeout=900, cwd=tmp_path)
    assert ok.returncode == 0 and "paper2_covert2: ok" in ok.stdout, ok.stdout + ok.stderr[-3000:]
    assert "WARNING" not in ok.stderr, ok.stderr
    built = sorted((tmp_path / "fmu-cache").glob("*/*.fmu"))
    assert len(built) == 6 and all(f.read_bytes() == (fmu_dir / f.name).read_bytes() for f in built), built
    sc = tmp_path / "can.toml"
    sc.write_text('[run]\nstop = 1.0\n[remote."f1.ctrl"]\ntransport = "can"\n')
    bad = subprocess.run([fm, "run", str(sc), "--out", str(tmp_path / "o")], capture_output=True, text=True, env=env,
                         timeout=900, cwd=tmp_path)
    err = bad.stderr.strip().splitlines()
    assert bad.returncode == 2 and len(err) == 1 and "formation-cosim[can]" in err[0], bad.stderr
    # an FMU alone, its description, and the Python API, in the core install
    cart = str(built[0].parent / "ReferenceCart.fmu")
    info = subprocess.run([fm, "info", cart], capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
    assert info.returncode == 0 and "default experiment: start 0, stop 150, step 0.01" in info.stdout, info.stderr
    one = subprocess.run([fm, "run", cart, "--stop", "1", "--out", str(tmp_path / "one"), "--no-figures"],
                         capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
    assert one.returncode == 0 and "ReferenceCart: ok in" in one.stdout, one.stderr[-3000:]
    api = subprocess.run([py, "-c", "import formation_cosim as fc; r = fc.run('paper2_covert2', stop=1.0); "
                                    "print(r.ok, len(r.columns), r.summary['robots']['f1']['attack_type'])"],
                         capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
    assert api.returncode == 0 and api.stdout.split()[0] == "True" and api.stdout.split()[2] == "covert", api.stderr
    for cmd in (["dbc", "paper2_covert2", "f1.ctrl", "--out", str(tmp_path / "x.dbc")],
                ["campaign", "detectors", "--out", str(tmp_path / "c")]):
        p = subprocess.run([fm, *cmd], capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
        assert p.returncode == 2 and "pip install 'formation-cosim[" in p.stderr and "Traceback" not in p.stderr, \
            p.stderr
