"""The project's FMUs as FMI 3.0 FMUs (pythonfmu3, `formation build-fmus --fmi 3`) and the
FMI 3.0 boundary of pythonfmu3's library compiled here with checked fixes (fmus/wrapper3.py):
fmpy's validation and simulation, the seven scenarios bit-identical to the FMI 2.0 FMUs, and
each fix against pythonfmu3's own binary."""

import filecmp
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from fmus import wrapper3
from fmus.build import MODELS
from fmus.native import NativePatchError
from orchestrator.cli import main
from tests.helpers import valgrind_errors

HERE = Path(__file__).parent / "fmi3"


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    """Probe.fmu (tests/fmu/fmi3/Probe.py, pythonfmu3's builder) unzipped twice: with the library
    compiled here ("ours") and with the binary pythonfmu3's wheel ships ("shipped")."""
    from pythonfmu3 import FmuBuilder

    tmp = tmp_path_factory.mktemp("probe")
    fmu = FmuBuilder.build_FMU(HERE / "Probe.py", dest=tmp)
    out = {}
    for which in ("ours", "shipped"):
        d = tmp / which
        with zipfile.ZipFile(fmu) as z:
            z.extractall(d)
        if which == "ours":
            (d / "binaries" / "x86_64-linux" / "Probe.so").write_bytes(wrapper3.compiled_library())
        out[which] = str(d)
    return out


def probe_case(probe, which, case, valgrind=False):
    """(exit status, the probe's JSON, stderr) of one case in its own process (under valgrind,
    with Python's allocator off so that every object is a block valgrind watches)."""
    cmd = [sys.executable, "-m", "tests.fmu.fmi3.probe", probe[which], case]
    env = dict(os.environ, PYTHONMALLOC="malloc") if valgrind else None
    if valgrind:
        cmd = ["valgrind", "-q", *cmd]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=Path(__file__).parents[2], env=env)
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
    return p.returncode, json.loads(lines[-1]) if lines else None, p.stderr


def test_the_fixes_apply_to_pythonfmu3_0_3_4_sources_only(tmp_path, monkeypatch):
    text = wrapper3.patched_sources()["src/pythonfmu/PySlaveInstance.cpp"]
    assert 'Py_BuildValue("i", vr[i])' not in text and "pyState = nullptr;" not in text
    copy = tmp_path / "export"
    shutil.copytree(wrapper3.SOURCES, copy)
    src = copy / "src" / "cppfmu" / "fmi_functions.cpp"
    src.write_text(src.read_text().replace("double endTime = currentCommunicationPoint;", "double endTime = 0;"))
    with pytest.raises(NativePatchError, match="is not that of pythonfmu3 0.3.4"):
        wrapper3.patched_sources(copy)
    monkeypatch.setattr(wrapper3, "SOURCES_SHA256", wrapper3.wrapper.sources_digest(copy))
    with pytest.raises(NativePatchError, match="matches 0 times, expected 1"):
        wrapper3.patched_sources(copy)


@pytest.mark.parametrize("which", ["ours", "shipped"])
def test_a_getter_that_returns_too_few_values_fails_the_call(probe, which):
    rc, out, err = probe_case(probe, which, "short_list")
    if which == "ours":
        assert rc == 0, err
        assert out["status"] == 4 and "returned 1 values for 2" in out["log"][-1][1]
        assert out["after"] == 0  # a well-formed call next: no Python error left over from the failed one
    else:  # the wheel's binary reads the missing item as NULL and leaves its IndexError set in the host
        assert rc == 1 and "returned a result with an exception set" in err


@pytest.mark.parametrize("case", ["not_a_number", "not_text"])
def test_a_value_of_another_type_fails_the_call(probe, case):
    rc, out, err = probe_case(probe, "ours", case)
    assert rc == 0 and out["status"] == 4, err
    rc, _, _ = probe_case(probe, "shipped", "not_text")
    assert rc != 0  # PyBytes_AsString(NULL): the wheel's binary dies of a signal


def invalid_accesses(stderr):
    """valgrind's invalid accesses, but those of ld.so's own strncmp on a library's rpath
    (dl-load.c, before any FMU code runs: valgrind's known report on this glibc)."""
    return [e for e in valgrind_errors(stderr) if "dl-load.c" not in e]


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")
@pytest.mark.parametrize("which", ["ours", "shipped"])
def test_a_call_after_a_python_exception_and_the_exit_touch_no_freed_memory(probe, which):
    rc, out, err = probe_case(probe, which, "raises_twice", valgrind=True)
    assert rc == 0 and out["status"] == [4, 4], err
    assert "probe: get_float64 fails" in out["log"][0][1]
    bad = invalid_accesses(err)
    if which == "ours":
        assert bad == [], bad[0]
    else:  # the instance released while the host holds it (fix 2), pyState used after its destructor (fix 1)
        assert any("finalizePythonInterpreter" in e for e in bad) and any("gcmodule.c" in e for e in bad)


def test_a_value_reference_above_2_31_reaches_python_unsigned(probe):
    rc, out, err = probe_case(probe, "ours", "big_reference")
    assert rc == 0 and out["status"] == 4, err
    assert "2147483651" in out["log"][-1][1]
    _, theirs, _ = probe_case(probe, "shipped", "big_reference")
    assert "-2147483645" in theirs["log"][-1][1]


@pytest.mark.parametrize("which", ["ours", "shipped"])
def test_do_step_writes_every_flag(probe, which):
    rc, out, err = probe_case(probe, which, "flags")
    assert rc == 0 and out["status"] == 0, err
    assert out["last"] == pytest.approx(0.1)
    if which == "ours":
        assert out["flags"] == [False, False, False]
    else:  # every flag as the host left it (the slave's True has no terminateSimulation attribute)
        assert out["flags"] == [True, True, True]


@pytest.mark.parametrize("which", ["ours", "shipped"])
def test_the_slave_is_told_the_start_time(probe, which):
    rc, out, err = probe_case(probe, which, "start_time")
    assert rc == 0, err
    assert out["seen"] == (5.0 if which == "ours" else 0.0)


@pytest.mark.parametrize("which", ["ours", "shipped"])
def test_state_calls_keep_no_reference_and_check_the_size(probe, which):
    rc, out, err = probe_case(probe, which, "state_cycle")
    assert rc == 0, err
    if which == "ours":
        assert abs(out["grown"]) < 50 and out["too_long"] == 4 and out["exact"] == 0
    else:  # one reference to None kept per fmi3SetFMUState
        assert 1900 <= out["grown"] <= 2100


def test_fmi3_fmus_are_valid_and_simulate_in_fmpy_as_the_fmi2_ones(fmu_dir, fmu3_dir):
    for model in MODELS:
        assert validate_fmu(str(fmu3_dir / f"{model}.fmu")) == [], model
        md3 = fmpy.read_model_description(str(fmu3_dir / f"{model}.fmu"))
        assert md3.fmiVersion == "3.0" and md3.coSimulation.canGetAndSetFMUstate  # fmpy's spelling
        kw = dict(stop_time=2.0, step_size=0.01, output_interval=0.01)
        r2 = fmpy.simulate_fmu(str(fmu_dir / f"{model}.fmu"), **kw)
        r3 = fmpy.simulate_fmu(str(fmu3_dir / f"{model}.fmu"), **kw)
        assert len(r2) == len(r3) == 201, model
        seen = []
        for name in r3.dtype.names:  # an FMI 3.0 array (fmpy: one field of n columns) is the 2.0 FMU's x[1]..x[n]
            cols = r3[name].reshape(len(r3), -1)
            names = [name] if r3[name].ndim == 1 else [f"{name}[{i + 1}]" for i in range(cols.shape[1])]
            for j, n in enumerate(names):
                assert np.array_equal(r2[n], cols[:, j]), (model, n)
            seen += names
        assert sorted(seen) == sorted(r2.dtype.names), model
        arrays = [v.name for v in md3.modelVariables if v.dimensions]
        assert arrays or model in ("ReferenceCart", "RobotPlant", "Attacker"), model


def test_seven_scenarios_with_fmi3_fmus_are_bit_identical_to_fmi2(run_all, fmu3_dir, tmp_path):
    assert main(["run", "all", "--out", str(tmp_path), "--fmus", str(fmu3_dir), "--no-figures", "-q"]) == 0
    names = sorted(p.parent.name for p in run_all.glob("*/results.csv"))
    assert len(names) == 7
    for name in names:
        assert filecmp.cmp(run_all / name / "results.csv", tmp_path / name / "results.csv", shallow=False), name


def test_an_array_parameter_is_set_whole_and_read_as_its_elements(fmu3_dir):
    """init.x_hat, one FMI 3.0 Float64[5], given as a list: the observer starts there (x_hat at
    t = 0 is what was set, element by element)."""
    from cosim_core.master import Master
    from cosim_core.system import System

    system = System("one", {}, [])
    system.add("ctrl", str(fmu3_dir / "LeaderController.fmu"), **{"init.x_hat": [0.1, 0.2, 0.3, 0.4, 0.5]})
    from orchestrator.run.runner import make_components

    m = Master(system, make_components(system), step_size=0.01, stop=0.01,
               record=[("ctrl", f"x_hat[{i}]") for i in range(1, 6)])
    m.setup()
    res = m.run()
    m.terminate()
    assert res.error is None
    assert list(res.data[0][1:]) == [0.1, 0.2, 0.3, 0.4, 0.5]


def test_an_ssp_1_0_system_of_fmi3_fmus_exports_and_runs_as_the_scenario(fmu3_dir, tmp_path):
    """formation export with the FMI 3.0 FMUs writes an SSP 1.0 package that names them; run
    from that file, every column the scenario's run records is the same, value for value."""
    import csv

    ssp = tmp_path / "p.ssp"
    assert main(["export", "paper1_case2", "--out", str(ssp), "--fmus", str(fmu3_dir)]) == 0
    with zipfile.ZipFile(ssp) as z:
        fmus = [n for n in z.namelist() if n.endswith(".fmu")]
        assert fmus and all(b'fmiVersion="3.0"' in zipfile.ZipFile(z.open(n)).read("modelDescription.xml")
                            for n in fmus)
    assert main(["run", str(ssp), "--out", str(tmp_path / "ssp"), "--no-figures", "-q"]) == 0
    assert main(["run", "paper1_case2", "--fmus", str(fmu3_dir), "--out", str(tmp_path / "sc"), "--no-figures",
                 "-q"]) == 0
    a = list(csv.reader(open(next((tmp_path / "ssp").glob("*/results.csv")))))
    b = list(csv.reader(open(tmp_path / "sc" / "paper1_case2" / "results.csv")))
    common = [c for c in b[0] if c in a[0]]
    assert len(common) == len(b[0]) and len(a) == len(b) > 100
    ia, ib = [a[0].index(c) for c in common], [b[0].index(c) for c in common]
    assert all([ra[i] for i in ia] == [rb[i] for i in ib] for ra, rb in zip(a[1:], b[1:]))


def test_a_formation_of_fmi2_and_fmi3_fmus_is_the_fmi2_formation(fmu_dir, fmu3_dir, tmp_path):
    """The plants and the detectors FMI 3.0, the controllers, the cart and the attacker FMI 2.0,
    in one system: the covert attack's run is byte for byte the all-FMI 2.0 one."""
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for model in MODELS:
        src = fmu3_dir if model in ("RobotPlant", "AuxDetector") else fmu_dir
        (mixed / f"{model}.fmu").symlink_to(src / f"{model}.fmu")
    for name, d in (("two", fmu_dir), ("mixed", mixed)):
        assert main(["run", "paper2_covert2", "--fmus", str(d), "--out", str(tmp_path / name), "--no-figures",
                     "-q"]) == 0
    assert filecmp.cmp(tmp_path / "two" / "paper2_covert2" / "results.csv",
                       tmp_path / "mixed" / "paper2_covert2" / "results.csv", shallow=False)
