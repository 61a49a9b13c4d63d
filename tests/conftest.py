"""Shared fixtures: FMUs built once per test session into a temporary folder."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

TIERS = ("unit", "fmu", "cosim", "generic", "bridges", "robust")
_LOAD: list = []


def pytest_configure(config):
    """``FORMATION_TEST_LOAD=N``: N processes of this run keep N cores busy for the whole run
    (the tests that start processes, VMs and networks are shown to pass on a loaded machine).

    A run started in the background by a shell without job control (``(pytest &)``) ignores
    SIGINT, and so would every process a test starts: the tests that stop a process with
    Ctrl-C would then wait for nothing. The tests' processes get the default Ctrl-C back."""
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    n = int(os.environ.get("FORMATION_TEST_LOAD", "0") or 0)
    if n > 0 and not hasattr(config, "workerinput"):  # once per run, not per xdist worker
        _LOAD.extend(subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n))


def pytest_unconfigure(config):
    while _LOAD:
        p = _LOAD.pop()
        p.kill()
        p.wait()


def pytest_collection_modifyitems(config, items):
    """Each test carries the marker of its tier (its folder): `pytest -m unit` runs the pure
    math in seconds, `-m "not bridges and not robust"` skips the transports and the soak.

    With pytest-xdist (`-n 2 --dist loadgroup`, what `.ci/run` runs) two groups stay on one
    worker each: the tests of the VM (one VM at a time, a guest under emulation takes a core)
    and the tests on `run_all` (every shipped scenario run once, not once per worker)."""
    for item in items:
        tier = Path(str(item.fspath)).parent.name
        if tier in TIERS:
            item.add_marker(getattr(pytest.mark, tier))
        if item.get_closest_marker("vm"):
            item.add_marker(pytest.mark.xdist_group("vm"))
        elif "run_all" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("run_all"))
        elif item.module.__name__.endswith("test_drives"):  # one run of scripts/drives.py for the module
            item.add_marker(pytest.mark.xdist_group("drives"))


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    from fmus.build import build_fmus

    d = tmp_path_factory.mktemp("fmus")
    build_fmus(d)
    # the CLI and the runner use the same FMUs (no second build)
    from orchestrator.run import build

    os.environ["FORMATION_FMU_CACHE"] = str(d.parent / "fmu_cache")
    target = build.fmu_cache_dir()
    target.parent.mkdir(parents=True, exist_ok=True)
    if not target.exists():
        target.symlink_to(d, target_is_directory=True)
    return d


@pytest.fixture(scope="session")
def run_all(fmu_dir, tmp_path_factory):
    """Every shipped scenario run once by the main job (`formation run all`)."""
    from orchestrator.cli import main

    out = tmp_path_factory.mktemp("run_all")
    assert main(["run", "all", "--out", str(out), "--fmus", str(fmu_dir)]) == 0
    return out


@pytest.fixture(scope="session")
def fmu3_dir(tmp_path_factory):
    """The six FMUs built for FMI 3.0 (pythonfmu3), once per session."""
    from fmus.build import build_fmus

    d = tmp_path_factory.mktemp("fmus3")
    build_fmus(d, fmi=3)
    return d
