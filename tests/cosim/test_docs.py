"""The documentation's notebook (docs/tutorial/python.md) runs as written: its ``python``
blocks run in order in one namespace, in a fresh folder, and each ``text`` block right under
one is what that block must print, line for line."""

import contextlib
import io
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.cosim
CELL = re.compile(r"```python\n(.*?)```(?:\s*```text\n(.*?)```)?", re.S)


def cells(page: Path):
    """(code, expected output or None) of every python block of ``page``."""
    return [(code, out) for code, out in CELL.findall(page.read_text())]


def test_the_python_tutorial_runs_as_written(fmu_dir, tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    page = ROOT / "docs" / "tutorial" / "python.md"
    blocks = cells(page)
    assert len(blocks) >= 8 and sum(out is not None for _, out in blocks) >= 6
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    for i, (code, expected) in enumerate(blocks, 1):
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            exec(compile(code, f"{page.name} block {i}", "exec"), ns)
        if expected is not None:
            got = [ln.rstrip() for ln in buf.getvalue().rstrip("\n").split("\n")]
            assert got == [ln.rstrip() for ln in expected.rstrip("\n").split("\n")], f"block {i}:\n{code}"
    assert (tmp_path / "residual.png").stat().st_size > 10_000  # the plot cell drew something
    assert (tmp_path / "out" / "covert1" / "figures" / "trajectories.png").is_file()


CONSOLE = re.compile(r"```console\n(.*?)```", re.S)
TEXT_AFTER_PYTHON = re.compile(r"```python\n(.*?)```\s*```text\n(.*?)```", re.S)
WALL = re.compile(r"ok in [\d.]+ s")  # a run's wall time: the one number that is not the run's


def console_steps(block: str) -> list:
    """(command, the lines it prints) of a console block: ``$ formation ...`` and its output."""
    steps = []
    for line in block.rstrip("\n").split("\n"):
        if line.startswith("$ "):
            steps.append((line[2:], []))
        elif steps:
            steps[-1][1].append(line)
    return steps


def run_console(command: str, cwd: Path) -> list:
    import shlex
    import subprocess
    import sys

    args = shlex.split(command)
    assert args[0] == "formation", command
    import os

    env = {**os.environ, "PYTHONPATH": str(ROOT)}  # this checkout's package, from the page's own folder
    p = subprocess.run([sys.executable, "-m", "orchestrator.cli", *args[1:]], cwd=cwd, capture_output=True, text=True,
                       timeout=600, env=env)
    assert p.returncode == 0, f"{command}: exit {p.returncode}: {p.stderr}"
    return [WALL.sub("ok in <t> s", ln.rstrip()) for ln in p.stdout.rstrip("\n").split("\n")]


def check_console(page: Path, block: str, cwd: Path) -> None:
    for command, expected in console_steps(block):
        got = run_console(command, cwd)
        if expected:
            assert got == [WALL.sub("ok in <t> s", ln.rstrip()) for ln in expected], f"{page.name}: {command}"


def test_the_first_run_page_runs_as_written(fmu_dir, tmp_path):
    page = ROOT / "docs" / "tutorial" / "first-run.md"
    blocks = CONSOLE.findall(page.read_text())
    assert len(blocks) == 3
    for block in blocks:
        check_console(page, block, tmp_path)
    assert (tmp_path / "out" / "paper2_covert1" / "results.csv").is_file()
    assert (tmp_path / "out" / "threshold" / "paper1_case2" / "results.csv").is_file()


def test_the_another_tool_page_runs_the_export_in_libcosim_as_written(fmu_dir, tmp_path):
    """The export, the page's libcosim script (a separate Python process, as a user runs it) and
    this project's own run of the same portable system, each printing what the page says."""
    import subprocess
    import sys

    pytest.importorskip("libcosimpy")
    page = ROOT / "docs" / "tutorial" / "another-tool.md"
    text = page.read_text()
    blocks = CONSOLE.findall(text)
    check_console(page, blocks[0], tmp_path)  # formation export
    script, expected = TEXT_AFTER_PYTHON.findall(text)[0]
    (tmp_path / "run_in_libcosim.py").write_text(script)
    p = subprocess.run([sys.executable, "run_in_libcosim.py"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr
    assert p.stdout.rstrip("\n").split("\n") == expected.rstrip("\n").split("\n")
    check_console(page, blocks[1], tmp_path)  # the same system here: the same alarm


def test_the_campaign_page_runs_its_minute_campaign(fmu_dir, tmp_path):
    import json

    import pyarrow.parquet as pq

    page = ROOT / "docs" / "tutorial" / "campaign.md"
    block = CONSOLE.findall(page.read_text())[0]
    (command, expected), = console_steps(block)
    assert command == "formation campaign quick --out out/quick" and expected == []
    out = run_console(command, tmp_path)
    assert any(ln.startswith("quick: 10 of 10 runs in out/quick/table; 10 ran now (0 failed)") for ln in out), out
    folder = tmp_path / "out" / "quick"
    table = pq.read_table(folder / "runs.parquet").to_pandas()
    assert len(table) == 30 and set(table["attack"].fillna("none")) == {"none", "fdi", "covert"}  # 10 runs x 3 robots
    assert json.loads((folder / "campaign.json").read_text())["runs"] == 10
    assert (folder / "thresholds.json").is_file() and (folder / "report.md").is_file()


def test_the_remote_page_serves_the_leaders_controller_as_written(fmu_dir, tmp_path):
    """The page's scenario file, key file, server (a process of its own, on a free port instead of
    7447) and run: the page's lines, and every value of the all-local run of the same scenario."""
    import os
    import signal
    import subprocess
    import sys

    from tests.helpers import free_port, wait_line

    page = ROOT / "docs" / "tutorial" / "remote.md"
    port = str(free_port())
    text = page.read_text().replace("127.0.0.1:7447", f"127.0.0.1:{port}")
    toml = re.findall(r"```toml\n(.*?)```", text, re.S)[0]
    (tmp_path / "remote_covert1.toml").write_text(toml)
    setup, run = CONSOLE.findall(text)[:2]
    (keygen, key_out), (serve, _) = console_steps(setup)
    assert run_console(keygen, tmp_path) == key_out
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    import shlex

    server = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", *shlex.split(serve)[1:]], cwd=tmp_path,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    output = None
    try:
        output = wait_line(server, lambda ln: ln.strip() == "ready", 120, "the page's formation serve")
        check_console(page, run, tmp_path)
        local = run_console("formation run paper2_covert1 --stop 95 --out local --no-figures", tmp_path)
        assert local[0].startswith("paper2_covert1: ok") and local[0].endswith("aux alarms: leader 90.02")
        assert (tmp_path / "out" / "remote_covert1" / "results.csv").read_bytes() == \
            (tmp_path / "local" / "paper2_covert1" / "results.csv").read_bytes()
    finally:
        server.send_signal(signal.SIGINT)  # Ctrl-C: it prints its counters and ends
        out = output.all() if output is not None else server.communicate(timeout=60)[0]
    assert server.returncode == 0 and "served leader.ctrl: {" in out and '"forged": 0' in out, out


def test_the_command_line_reference_is_the_parsers():
    """docs/reference/cli.md holds the reference as text (GitHub shows it); it must be what the
    parser says, every command and option (scripts/cli_reference.py writes it)."""
    import subprocess
    import sys

    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "cli_reference.py"), "--check"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    text = (ROOT / "docs" / "reference" / "cli.md").read_text()
    for command in ("run", "serve", "keygen", "can-gateway", "campaign", "validate"):
        assert f"### formation {command}\n" in text, command
    assert "`--key-file` `KEY_FILE`" in text and "`--open`" in text


def test_the_foxglove_page_writes_and_reads_its_mcap_as_written(fmu_dir, tmp_path):
    """The page's `--format mcap` run and its reading with the mcap library (a Python process of
    its own, from the run's folder), printing the page's alarm line."""
    import subprocess
    import sys

    pytest.importorskip("mcap")
    page = ROOT / "docs" / "how-to" / "foxglove.md"
    text = page.read_text()
    mcap_run = next(b for b in CONSOLE.findall(text) if "--format mcap" in b)
    check_console(page, mcap_run, tmp_path)
    script, expected = TEXT_AFTER_PYTHON.findall(text)[0]
    (tmp_path / "read_alarms.py").write_text(script)
    p = subprocess.run([sys.executable, "read_alarms.py"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.rstrip("\n").split("\n") == expected.rstrip("\n").split("\n")
