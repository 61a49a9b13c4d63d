"""Runs on reused FMU instances (a campaign worker's KeptMasters: fmi2Terminate, then fmi2Reset
and the next run's parameters) give the results of runs on fresh instances, bit for bit: every
shipped scenario, and a noisy run after a run with another seed."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from cosim_core.component import LocalFMU
from orchestrator.model.scenario import load_scenario, resolve, shipped_scenarios
from orchestrator.run.build import KeptMasters
from orchestrator.run.runner import run_in_memory

STOP = 105.0  # past every shipped scenario's attack onset (80-100 s) and the mitigation's start
NOISE = dict(x=0.005, y=0.005, theta=0.002, v=0.005, w=0.005, L=0.005, psi=0.002, tau_v=0.05, tau_w=0.02)


@pytest.fixture
def resets(monkeypatch):
    """The count of instances reset (not instantiated) and of resets that succeeded."""
    count = {"reset": 0, "ok": 0}
    original = LocalFMU._reset

    def counted(self, *args):
        count["reset"] += 1
        ok = original(self, *args)
        count["ok"] += ok
        return ok
    monkeypatch.setattr(LocalFMU, "_reset", counted)
    return count


def noisy(sc, seed):
    return sc.replace(noise=dataclasses.replace(sc.noise, seed=seed, **NOISE))


def same(a, b):
    return a.result.columns == b.result.columns and np.array_equal(a.result.data, b.result.data)


@pytest.mark.parametrize("name", shipped_scenarios(), ids=lambda p: Path(p).stem)
def test_a_run_on_reset_instances_equals_a_run_on_fresh_ones(fmu_dir, name, resets):
    sc = load_scenario(resolve(name)).replace(run={"stop": STOP})
    kept = KeptMasters()
    before = run_in_memory(noisy(sc, 2), fmu_dir, summarize=False, kept=kept)  # other parameters: noise, seed 2
    assert before.error is None and resets["reset"] == 0
    reused = run_in_memory(sc, fmu_dir, summarize=False, kept=kept)
    n = len(reused.system.components)
    assert resets == {"reset": n, "ok": n}  # every instance reset, none made anew
    fresh = run_in_memory(sc, fmu_dir, summarize=False)
    assert reused.error is None and fresh.error is None
    assert same(reused, fresh), name
    if Path(name).stem == "paper2_covert1":  # noise: seed 1 on the instances of the run with seed 2
        reused = run_in_memory(noisy(sc, 1), fmu_dir, summarize=False, kept=kept)
        fresh = run_in_memory(noisy(sc, 1), fmu_dir, summarize=False)
        assert same(reused, fresh)
        assert not same(reused, before)  # the seeds differ, so do the numbers


def test_a_failed_run_leaves_nothing_kept_and_the_next_run_instantiates(fmu_dir, resets):
    sc = load_scenario(resolve("attack_free")).replace(run={"stop": 2.0})
    kept = KeptMasters()
    run_in_memory(sc, fmu_dir, summarize=False, kept=kept)
    bad = sc.replace(run={"stop": 2.0}, noise=dataclasses.replace(sc.noise, x=1e300, seed=3))  # diverges
    out = run_in_memory(bad, fmu_dir, summarize=False, kept=kept)
    assert out.error is not None and resets["ok"] > 0
    assert kept.take(KeptMasters.shape(out.system, {})) is None and not kept._kept
    again = run_in_memory(sc, fmu_dir, summarize=False, kept=kept)
    fresh = run_in_memory(sc, fmu_dir, summarize=False)
    assert same(again, fresh)
