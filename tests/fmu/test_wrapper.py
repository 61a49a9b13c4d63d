"""pythonfmu's library compiled from its published sources (fmus/wrapper.py): the fixes apply to
those sources only, and FMUs built on it compute bit for bit what FMUs on pythonfmu's own
binary compute, with the leak that binary has gone."""

import shutil
import sys

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave

from cosim_core.safezip import extract
from fmus import native, wrapper
from fmus.build import MODELS, build_fmus
from fmus.native import NativePatchError, real_name
from orchestrator.model.scenario import load_scenario, resolve
from orchestrator.run.runner import run_in_memory


@pytest.fixture(scope="module")
def shipped_dir(tmp_path_factory):
    """The same FMUs on pythonfmu's wheel binary (the exit fix in its bytes)."""
    mp = pytest.MonkeyPatch()
    mp.setenv(wrapper.ENV, "shipped")
    try:
        d = tmp_path_factory.mktemp("shipped_fmus")
        build_fmus(d)
    finally:
        mp.undo()
    return d


def _library(fmu_dir, model, tmp_path):
    d = extract(fmu_dir / f"{model}.fmu", tmp_path / model, what="FMU")
    return (d / "binaries" / "linux64" / real_name(model)).read_bytes()


def test_the_fixes_apply_to_pythonfmu_0_7_0_sources_only(tmp_path, monkeypatch):
    files = wrapper.patched_sources()
    text = files["src/pythonfmu/PySlaveInstance.cpp"]
    assert 'PyObject_CallMethod(pInstance_, "' not in text.replace('"setup_experiment"', "")
    assert "Py_BuildValue(\"i\", vr[i])" not in text and "pyState = nullptr;\n}" not in text
    copy = tmp_path / "export"
    shutil.copytree(wrapper.SOURCES, copy)
    src = copy / "src" / "pythonfmu" / "PySlaveInstance.cpp"
    src.write_bytes(src.read_bytes().replace(b'"do_step", "(dd)"', b'"do_step", "(ff)"'))
    with pytest.raises(NativePatchError, match="is not that of pythonfmu 0.7.0"):
        wrapper.patched_sources(copy)
    # sources that pass the digest but where a fix no longer matches: refused, not half-patched
    monkeypatch.setattr(wrapper, "SOURCES_SHA256", wrapper.sources_digest(copy))
    with pytest.raises(NativePatchError, match="matches 0 times, expected 1"):
        wrapper.patched_sources(copy)


def test_the_wrapper_choice_is_checked(monkeypatch):
    monkeypatch.setenv(wrapper.ENV, "fast")
    with pytest.raises(NativePatchError, match="expected 'source' or 'shipped'"):
        wrapper.kind()
    monkeypatch.setenv(wrapper.ENV, "shipped")
    assert wrapper.kind() == "shipped"


def test_both_libraries_have_the_exit_fix_and_export_the_same_functions(fmu_dir, shipped_dir, tmp_path):
    ours, theirs = _library(fmu_dir, "RobotPlant", tmp_path / "a"), _library(shipped_dir, "RobotPlant", tmp_path / "b")
    assert wrapper.has_exit_fix(ours) and wrapper.has_exit_fix(theirs) and native.is_patched(theirs)
    assert ours != theirs and native._exports(ours) == native._exports(theirs) and len(native._exports(ours)) == 34


def test_a_scenario_is_bit_identical_on_both_libraries(fmu_dir, shipped_dir):
    # every kind of call (get/set of each type, steps, the attack's time events, the detector's
    # alarm, the FLNN) through pythonfmu's binary and through the library compiled here
    sc = load_scenario(resolve("paper1_case3")).replace(run={"stop": 110.0})  # f1's alarm, then the FLNN's
    a = run_in_memory(sc, fmu_dir, summarize=False).result
    b = run_in_memory(sc, shipped_dir, summarize=False).result
    assert a.error is None and b.error is None
    assert a.columns == b.columns and np.array_equal(a.data, b.data)
    alarm = a.data[:, a.columns.index("f1.ctrl.alarm")]
    assert alarm[0] == 0 and alarm[-1] == 1  # the attack was detected (and mitigated from 5 s later)


@pytest.mark.parametrize("which", ["compiled", "shipped"])
def test_set_fmu_state_releases_what_it_gets(fmu_dir, shipped_dir, tmp_path, which):
    # pythonfmu's binary keeps one reference to None per fmi2SetFMUstate (fix 3); here none
    d = fmu_dir if which == "compiled" else shipped_dir
    path = str(d / "Attacker.fmu")
    md = fmpy.read_model_description(path)
    unzipped = fmpy.extract(path, str(tmp_path / "x"))
    s = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="a")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    state = s.getFMUstate()
    before = sys.getrefcount(None)
    for _ in range(2000):
        s.setFMUstate(state)
    grown = sys.getrefcount(None) - before
    s.freeFMUstate(state)
    s.terminate()
    s.freeInstance()
    if which == "compiled":
        assert abs(grown) < 50
    else:  # the published binary's leak, which the fix is for: one reference per call
        assert 1900 <= grown <= 2100


def test_every_model_is_built_on_the_compiled_library(fmu_dir, tmp_path):
    if wrapper.kind() != "source":
        pytest.skip("no C++ compiler or Python headers here: the FMUs ship pythonfmu's binary")
    for model in MODELS:
        assert _library(fmu_dir, model, tmp_path) == wrapper.compiled_library()


def test_a_damaged_cached_library_is_compiled_again(fmu_dir, tmp_path, monkeypatch):
    if wrapper.kind() != "source":
        pytest.skip("no C++ compiler or Python headers here")
    good = wrapper.compiled_library()
    monkeypatch.setenv("FORMATION_FMU_CACHE", str(tmp_path / "fmus"))
    wrapper.compiled_library.cache_clear()
    try:
        key = wrapper._cache_key(wrapper._compiler(), wrapper._headers(), wrapper.patched_sources())
        cached = tmp_path / "pythonfmu" / f"libpythonfmu-export-{key}.so"
        cached.parent.mkdir()
        cached.write_bytes(good[: len(good) // 2])  # a build cut short
        assert wrapper.compiled_library() == good and cached.read_bytes() == good
        wrapper.compiled_library.cache_clear()
        assert wrapper.compiled_library() == good  # read back from the cache
    finally:
        wrapper.compiled_library.cache_clear()
