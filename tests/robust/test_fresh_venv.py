"""The README's two quick-start commands, verbatim, in a fresh virtual environment made from a
copy of the repository's files (the second with `-m unit`: the whole suite is CI's job)."""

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
    cmds = [ln for ln in block.group(1).splitlines() if ln.strip() and not ln.startswith("#")]
    assert len(cmds) == 2, cmds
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
    run_cmd, test_cmd = quick_start()
    main = subprocess.run(run_cmd, shell=True, cwd=repo, env=env, capture_output=True, text=True, timeout=1500)
    assert main.returncode == 0, main.stdout[-3000:] + main.stderr[-3000:]
    lines = main.stdout.splitlines()
    assert sum(": ok in " in ln for ln in lines) == 7 and lines[-1] == "report: out/report.md", main.stdout[-3000:]
    assert "paper2_covert2: ok" in main.stdout and "aux alarms: f1 80.04" in main.stdout
    assert (repo / "out" / "report.md").stat().st_size > 1000
    assert (repo / ".venv" / "bin" / "formation").is_file()
    tests = subprocess.run(test_cmd + " -m unit -p no:cacheprovider", shell=True, cwd=repo, env=env,
                           capture_output=True, text=True, timeout=1500)
    assert tests.returncode == 0, tests.stdout[-3000:] + tests.stderr[-3000:]
    assert re.search(r"\d+ passed", tests.stdout) and " failed" not in tests.stdout
