"""The master's FMI calls made in C (cosim_core/fastloop.c) give the Python loop's results bit
for bit, in one process and in partitions; they are the calls that run (no Python frame of the
master per FMU call); a failure in the C loop is reported as the Python loop reports it; a run
the C loop cannot make runs in Python."""

import ctypes
import dataclasses
import filecmp

import pytest

from cosim_core import fastloop
from cosim_core.component import LocalFMU
from cosim_core.component3 import LocalFMU3
from cosim_core.errors import ComponentError
from cosim_core.master import Master
from orchestrator.model.scenario import load_scenario
from orchestrator.run.runner import make_components, run_scenario, scenario_system

pytestmark = pytest.mark.skipif(fastloop.library() is None, reason="no C compiler or Python headers here")

SCENARIO = """
name = "{name}"
[formation]
robots = 5
topology = "tree"
branching = 2
[run]
stop = 2.0
processes = {processes}
[noise]
seed = 7
[[attack]]
robot = "f3"
type = "covert"
onset = 0.5
offset = [0.5, -0.5]
"""


def scenario(tmp_path, name, processes):
    f = tmp_path / f"{name}.toml"
    f.write_text(SCENARIO.format(name=name, processes=processes))
    return load_scenario(f)


def _python_loop(monkeypatch):
    monkeypatch.setenv(fastloop.ENV, "0")  # the workers of a partitioned run read it when they start
    fastloop.library.cache_clear()


@pytest.fixture(params=[2, 3], ids=["fmi2", "fmi3"])
def fmus(request):
    """The FMI 2.0 FMUs, or the FMI 3.0 ones (the C loop calls fmi3SetFloat64 and the rest)."""
    return request.getfixturevalue("fmu_dir" if request.param == 2 else "fmu3_dir")


@pytest.mark.parametrize("processes", [1, 2])
def test_c_loop_equals_python_loop_bit_for_bit(processes, fmus, tmp_path, monkeypatch):
    fmu_dir = fmus
    c = run_scenario(scenario(tmp_path, "c", processes), tmp_path / "c", fmu_dir, make_figures=False)
    _python_loop(monkeypatch)
    try:
        py = run_scenario(scenario(tmp_path, "py", processes), tmp_path / "py", fmu_dir, make_figures=False)
    finally:
        monkeypatch.delenv(fastloop.ENV)
        fastloop.library.cache_clear()
    assert filecmp.cmp(c.out_dir / "results.csv", py.out_dir / "results.csv", shallow=False)
    assert c.result.steps == py.result.steps == 200


def test_the_c_loop_makes_the_calls(fmus, tmp_path, monkeypatch):
    """No FMU call of the run goes through LocalFMU's (or LocalFMU3's) Python methods once the loop runs."""
    calls = {"py": 0}
    for cls in (LocalFMU, LocalFMU3):
        for name in ("set_inputs", "get_range", "get_state_outputs", "step"):
            orig = getattr(cls, name)

            def counted(self, *a, _orig=orig, **kw):
                calls["py"] += 1
                return _orig(self, *a, **kw)
            monkeypatch.setattr(cls, name, counted)
    system, _ = scenario_system(scenario(tmp_path, "n", 1), fmus)
    m = Master(system, make_components(system), step_size=0.01, stop=1.0, record=[])
    m.setup()
    res = m.run()
    m.terminate()
    assert res.error is None and res.steps == 100
    assert calls["py"] == 0


def _fail_steps_from(victim, when, monkeypatch):
    """``victim``'s fmi2DoStep answers fmi2Error from ``when`` on, in both loops."""
    real_do = victim.fmu.dll.fmi2DoStep
    proto = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)

    def failing(comp, t, h, flag):
        return 3 if t >= when - 1e-9 else real_do(comp, ctypes.c_double(t), ctypes.c_double(h), flag)
    hook = proto(failing)
    io = LocalFMU.fast_io(victim)
    monkeypatch.setattr(victim, "fast_io", lambda: io._replace(do=ctypes.cast(hook, ctypes.c_void_p).value))
    victim._raw_do = hook


def _fail_reads_from(victim, call, monkeypatch):
    """``victim``'s fmi2GetReal answers fmi2Error from its ``call``-th call on, in both loops."""
    real_get = victim.fmu.dll.fmi2GetReal
    proto = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)
    calls = [0]

    def failing(comp, vr, n, val):
        calls[0] += 1
        return 3 if calls[0] >= call else real_get(comp, ctypes.cast(vr, ctypes.POINTER(ctypes.c_uint)), n,
                                                   ctypes.cast(val, ctypes.POINTER(ctypes.c_double)))
    hook = proto(failing)
    io = LocalFMU.fast_io(victim)
    monkeypatch.setattr(victim, "fast_io", lambda: io._replace(get=ctypes.cast(hook, ctypes.c_void_p).value))
    victim._raw_get = hook


@pytest.mark.parametrize("call", ["doStep", "getReal after the step"])
def test_a_failure_in_the_c_loop_reads_as_in_python(call, fmu_dir, tmp_path, monkeypatch):
    """A doStep that fails (fmi2Error from the FMU's C interface), or the read after a step
    (the cart's only read), ends the run with the component, the time and the call named, the
    rows before it kept: the same error in both loops."""
    errors = {}
    for loop in ("c", "py"):
        if loop == "py":
            _python_loop(monkeypatch)
        system, _ = scenario_system(scenario(tmp_path, loop, 1), fmu_dir)
        comps = make_components(system)
        m = Master(system, comps, step_size=0.01, stop=1.0, record="all")
        m.setup()
        if call == "doStep":
            _fail_steps_from(comps["f2.plant"], 0.5, monkeypatch)
        else:  # its first read is the initial one, the 51st the one after the step to 0.5 s
            _fail_reads_from(comps["cart"], 51, monkeypatch)
        res = m.run()
        m.terminate()
        errors[loop] = (type(res.error), str(res.error), res.steps, len(res.data))
    monkeypatch.delenv(fastloop.ENV)
    fastloop.library.cache_clear()
    assert errors["c"] == errors["py"]
    kind, text, steps, rows = errors["c"]
    if call == "doStep":
        assert kind is ComponentError and "'f2.plant' failed at t=0.5 s: doStep" in text
        assert steps == 50 and rows == 51
    else:
        assert kind is ComponentError and "'cart' failed at t=0.5 s: output evaluation" in text


def test_runs_the_c_loop_cannot_make_run_in_python(fmu_dir, tmp_path):
    """Gauss-Seidel ordering and a connection with a transformation keep the Python loop."""
    system, _ = scenario_system(scenario(tmp_path, "gs", 1), fmu_dir)
    m = Master(system, make_components(system), step_size=0.01, stop=0.1, ordering="gauss-seidel", record=[])
    m.setup()
    try:
        assert fastloop.plan(m) is None
    finally:
        m.terminate()
    m = Master(system, make_components(system), step_size=0.01, stop=0.1, record=[])
    m.setup()
    try:
        assert fastloop.plan(m) is not None
        io = list(m.schedule.stage_io)  # a transformed input: its gather does more than read
        io[1] = io[1]._replace(inputs=io[1].inputs._replace(plain=False))
        m.schedule = dataclasses.replace(m.schedule, stage_io=tuple(io))
        assert fastloop.plan(m) is None
    finally:
        m.terminate()


def test_a_short_or_foreign_value_buffer_is_an_exception_not_a_crash(fmu_dir, tmp_path):
    system, _ = scenario_system(scenario(tmp_path, "b", 1), fmu_dir)
    m = Master(system, make_components(system), step_size=0.01, stop=0.1, record=[])
    m.setup()
    try:
        p = fastloop.plan(m)
        a, b = p.resolve_segments[0]
        with pytest.raises(ValueError, match="value buffer"):
            p.run(a, b, [0.0] * 3, 0.0, 0.01, 0)
        with pytest.raises(ValueError, match="value buffer"):
            p.run(a, b, tuple(m.schedule.buffer()), 0.0, 0.01, 0)
        buf = ["x"] * m.schedule.total  # not numbers: the first input read from the cart's outputs
        with pytest.raises(TypeError):
            p.run(a, b, buf, 0.0, 0.01, 0)
        p.release()
    finally:
        m.terminate()
