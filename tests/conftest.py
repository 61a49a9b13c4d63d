"""Shared fixtures: FMUs built once per test session into a temporary folder."""

import os
from pathlib import Path

import pytest

TIERS = ("unit", "fmu", "cosim", "generic", "bridges", "robust")


def pytest_collection_modifyitems(config, items):
    """Each test carries the marker of its tier (its folder): `pytest -m unit` runs the pure
    math in seconds, `-m "not bridges and not robust"` skips the transports and the soak."""
    for item in items:
        tier = Path(str(item.fspath)).parent.name
        if tier in TIERS:
            item.add_marker(getattr(pytest.mark, tier))


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    from fmus.build import build_fmus

    d = tmp_path_factory.mktemp("fmus")
    build_fmus(d)
    # the CLI and the runner use the same FMUs (no second build)
    from orchestrator import runner

    os.environ["FORMATION_FMU_CACHE"] = str(d.parent / "fmu_cache")
    target = runner.fmu_cache_dir()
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
