"""The built FMUs in a plain C FMI 2.0 host (compiled here with gcc): instantiate, step, the
FMU state calls (get, set, serialize, deserialize, free), terminate, free, dlclose; glibc's
heap checks on (MALLOC_CHECK_=3). Before the exit-time fix of fmus/native.py this host
aborted at exit after the state calls ("free(): corrupted unsorted chunks")."""

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from fmus.build import MODELS
from fmus.native import is_patched
from orchestrator.core.component import describe_fmu
from orchestrator.core.safezip import extract
from tests.helpers import valgrind_errors

HERE = Path(__file__).parent / "c_host"
# pythonfmu 0.7.0 libraries are not linked to libpython (the interop issue records that
# dependency); until then the host itself links it, with --no-as-needed so the linker keeps it
# (input to drive, output to read) per model
SIGNALS = {"RobotPlant": ("torque.tau_v", "pose.x"), "LeaderController": ("y.x", "torque.tau_v"),
           "FollowerController": ("y.L", "torque.tau_v"), "AuxDetector": ("tau_hat.v", "residual.norm"),
           "Attacker": ("tau_in.tau_v", "tau_out.tau_v"), "ReferenceCart": (None, "pose.x")}


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.fail("gcc is needed to compile the C host (Debian: build-essential)")
    import fmpy

    out = tmp_path_factory.mktemp("c_host") / "host"
    libdir = sysconfig.get_config_var("LIBDIR")
    pyver = sysconfig.get_config_var("LDVERSION")
    subprocess.run(["gcc", "-O1", "-Wall", "-I", str(Path(fmpy.__file__).parent / "c-code"), str(HERE / "host.c"),
                    "-o", str(out), "-ldl", f"-L{libdir}", "-Wl,--no-as-needed", f"-lpython{pyver}",
                    f"-Wl,-rpath,{libdir}"], check=True)
    return out


def env():
    e = dict(os.environ, MALLOC_CHECK_="3", PYTHONHOME=sys.base_prefix,
             PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    return e


def unpacked(fmu_dir, model, tmp_path):
    d = extract(fmu_dir / f"{model}.fmu", tmp_path / model, what="FMU")
    md, variables = describe_fmu(fmu_dir / f"{model}.fmu")
    so = d / "binaries" / "linux64" / f"{model}.so"
    assert is_patched(so.read_bytes())
    vin, vout = SIGNALS[model]
    vr_in = variables[vin].vr if vin else variables["cart.w_profile"].vr + 10_000  # no Real input: set nothing
    return so, d / "resources", md.guid, vr_in, variables[vout].vr


def test_fmus_in_a_c_host_with_state_calls_20_runs(fmu_dir, host, tmp_path):
    runs = []
    for i in range(20):
        model = list(MODELS)[i % len(MODELS)]
        so, res, guid, vin, vout = unpacked(fmu_dir, model, tmp_path / str(i))
        p = subprocess.run([str(host), str(so), str(res), guid, "60", str(vin), str(vout)], env=env(),
                           capture_output=True, text=True, timeout=120)
        runs.append((model, p.returncode, p.stdout.strip(), p.stderr[-400:]))
    bad = [r for r in runs if r[1] != 0 and not (r[0] == "ReferenceCart" and r[1] == 4)]
    assert not bad, bad
    for model, rc, out, err in runs:
        if model == "ReferenceCart":  # setReal on a vr it does not have: logged as an error, the
            # next doStep fails (pythonfmu returns fmi2OK from setReal itself); no crash
            assert rc == 4 and "not Real inputs or parameters" in err and "fmi2DoStep" in err
            continue
        y, at_save, replay, size = out.split()
        assert float(at_save) == float(replay) and int(size) > 100  # the restored state is the saved one


def test_c_host_under_valgrind_no_invalid_access(fmu_dir, host, tmp_path):
    if shutil.which("valgrind") is None:
        pytest.fail("valgrind is needed (Debian: valgrind)")
    so, res, guid, vin, vout = unpacked(fmu_dir, "LeaderController", tmp_path)
    e = env()
    e["PYTHONMALLOC"] = "malloc"  # valgrind sees Python's own allocations
    e.pop("MALLOC_CHECK_")
    p = subprocess.run(["valgrind", "--leak-check=no", str(host), str(so), str(res), guid, "20",
                        str(vin), str(vout)], env=e, capture_output=True, text=True, timeout=600)
    # what remains (README, "Known limits"): reads of uninitialised values inside Py_FinalizeEx's
    # garbage collection, in the interpreter pythonfmu starts and finalizes itself; no access to
    # freed or unallocated memory
    # freed or unallocated memory. Ignored as well: the loader's word-wise strncmp reading past
    # an rpath string while it maps numpy's extension modules (glibc ld.so is_dst, a known
    # valgrind false positive)
    assert p.returncode == 0, p.stderr[-3000:]
    invalid = [b for b in valgrind_errors(p.stderr) if "is_dst (dl-load.c" not in b]
    assert not invalid, invalid[:3]
    assert "ERROR SUMMARY" in p.stderr
