"""A third transport arrives as an installed plugin: a distribution on sys.path (here the test
package tests/cosim/toy_plugin, with its dist-info) declares an entry point in the group
formation_cosim.transports, and a scenario uses it by name, with numbers unchanged."""

import sys
from pathlib import Path

import numpy as np
import pytest

from cosim_core import transports
from orchestrator.model.scenario import load_scenario, resolve
from orchestrator.run.runner import run_scenario

PLUGIN = Path(__file__).parent / "toy_plugin"


@pytest.fixture()
def toy_installed():
    sys.path.insert(0, str(PLUGIN))
    transports.reset()
    yield
    sys.path.remove(str(PLUGIN))
    sys.modules.pop("toy_transport", None)
    transports.reset()


def test_plugin_transport_runs_a_scenario_bit_for_bit(toy_installed, fmu_dir, tmp_path):
    assert {"zenoh", "can", "odrive", "toy"} <= set(transports.available())
    sc = load_scenario(resolve("paper2_covert1"))
    sc = sc.replace(run={"stop": 3.0})
    local = run_scenario(sc, tmp_path / "local", fmu_dir, make_figures=False)
    sc = sc.replace(remote={"leader.ctrl": {"transport": "toy"}, "f1.aux": {"transport": "toy", "delay_steps": 0}})
    toy = run_scenario(sc, tmp_path / "toy", fmu_dir, make_figures=False)
    assert np.array_equal(toy.result.data, local.result.data)
    assert toy.result.stats["remote"]["leader.ctrl"]["calls"] > 600


@pytest.mark.parametrize("caps", [(), ("split_reads",), ("lazy_outputs",), ("typed",), ("fusable",),
                                  ("fusable", "deferred_step"), ("split_reads", "lazy_outputs", "typed")])
def test_the_component_contract_minimal_and_with_each_capability(toy_installed, fmu_dir, tmp_path, caps):
    """The toy implements the required methods only, then each optional capability of
    cosim_core/protocol.py: the numbers are the local run's, bit for bit; the master
    uses a capability only when it is offered (split reads call get_range/get_state_outputs)."""
    from cosim_core.protocol import Capabilities, Component, capabilities

    sc = load_scenario(resolve("paper2_covert1")).replace(run={"stop": 2.0})
    local = run_scenario(sc, tmp_path / "local", fmu_dir, make_figures=False)
    remote = {"transport": "toy", "capabilities": list(caps)}
    toy = run_scenario(sc.replace(remote={"leader.ctrl": remote, "f1.plant": remote}), tmp_path / "toy", fmu_dir,
                       make_figures=False)
    assert np.array_equal(toy.result.data, local.result.data)
    for name in ("leader.ctrl", "f1.plant"):
        methods = set(toy.result.stats["remote"][name]["methods"])
        assert ({"get_range", "get_state_outputs"} & methods != set()) == ("split_reads" in caps), (name, methods)
    fused = {n for n in ("leader.ctrl", "f1.plant") if "eval_step" in toy.result.stats["remote"][n]["methods"]}
    # the plant is staged twice (its acceleration waits for the torque, its separation for the
    # leader's pose): only the controller evaluates and steps in one exchange
    assert fused == ({"leader.ctrl"} if "fusable" in caps else set()), fused
    # deferred: its readers set their inputs apart, so it answers before it steps (no undefer)
    assert "undefer" not in toy.result.stats["remote"]["leader.ctrl"]["methods"]
    required = {m: (lambda self, *a: None) for m in ("setup", "set_inputs", "step", "get_outputs", "get_extra",
                                                     "terminate")}
    bare = type("Bare", (Component,), {**required, "split_reads": True})()  # a flag without its methods: none
    assert capabilities(bare) == Capabilities()
    del required["get_extra"]
    with pytest.raises(TypeError, match="get_extra"):  # the required methods are abstract
        type("Lacking", (Component,), required)()


def test_unknown_transport_and_option_named_with_suggestion(toy_installed, tmp_path):
    from cosim_core.errors import ScenarioError

    f = tmp_path / "s.toml"
    f.write_text('[remote."leader.ctrl"]\ntransport = "toy"\ndelay_step = 0\n')
    with pytest.raises(ScenarioError, match=r"unknown key 'delay_step' for transport 'toy' \(did you mean 'delay_st"):
        load_scenario(f)
    f.write_text('[remote."leader.ctrl"]\ntransport = "pigeon"\n')
    with pytest.raises(ScenarioError,
                       match="transport must be one of 'can', 'cia402', 'odrive', 'toy', 'zenoh', got 'pigeon'"):
        load_scenario(f)
