"""The built FMUs in a plain C FMI 2.0 host (compiled here with gcc): instantiate, step, the
FMU state calls (get, set, serialize, deserialize, free), terminate, free, dlclose; glibc's
heap checks on (MALLOC_CHECK_=3). The host is not linked to libpython and nothing is
preloaded: the FMU's binary brings its dependencies (fmus/native.py). Before the exit-time fix
of fmus/native.py this host aborted at exit after the state calls ("free(): corrupted unsorted
chunks")."""

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

from fmus.build import MODELS
from fmus.native import is_patched, recorded_libpython
from orchestrator.core.component import describe_fmu
from orchestrator.core.safezip import extract
from tests.helpers import valgrind_errors

HERE = Path(__file__).parent / "c_host"
# (input to drive, output to read) per model; the cart has no Real input
SIGNALS = {"RobotPlant": ("torque.tau_v", "pose.x"), "LeaderController": ("y.x", "torque.tau_v"),
           "FollowerController": ("y.L", "torque.tau_v"), "AuxDetector": ("tau_hat.v", "residual.norm"),
           "Attacker": ("tau_in.tau_v", "tau_out.tau_v"), "ReferenceCart": (None, "pose.x")}


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    """The host: dlopen and the fmi2 calls only; not linked to libpython, no LD_PRELOAD."""
    if shutil.which("gcc") is None:
        pytest.fail("gcc is needed to compile the C host (Debian: build-essential)")
    import fmpy

    out = tmp_path_factory.mktemp("c_host") / "host"
    subprocess.run(["gcc", "-O1", "-Wall", "-I", str(Path(fmpy.__file__).parent / "c-code"), str(HERE / "host.c"),
                    "-o", str(out), "-ldl"], check=True)
    assert "libpython" not in subprocess.run(["ldd", str(out)], capture_output=True, text=True).stdout
    return out


def env(**extra):
    """A clean environment: nothing tells Python where it or numpy is."""
    e = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "LD_", "FORMATION_"))}
    return dict(e, MALLOC_CHECK_="3", **extra)


def unpacked(fmu_dir, model, tmp_path):
    d = extract(fmu_dir / f"{model}.fmu", tmp_path / model, what="FMU")
    md, variables = describe_fmu(fmu_dir / f"{model}.fmu")
    so = d / "binaries" / "linux64" / f"{model}.so"
    data = so.read_bytes()
    assert is_patched(data) and recorded_libpython(data)[0] == [sysconfig.get_config_var("INSTSONAME")]
    vin, vout = SIGNALS[model]
    return so, d / "resources", md.guid, str(variables[vin].vr) if vin else "-", str(variables[vout].vr)


def run_host(host, fmu, steps, e):
    so, res, guid, vin, vout = fmu
    return subprocess.run([str(host), str(so), str(res), guid, str(steps), vin, vout], env=e,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("model", list(MODELS))
def test_each_fmu_alone_in_a_c_host(fmu_dir, host, tmp_path, model):
    """Two instances, 1,000 steps on the same inputs, get/set/serialize/deserialize state
    across the instances, terminate, free: exit 0 under glibc's heap checks, three runs."""
    fmu = unpacked(fmu_dir, model, tmp_path)
    for _ in range(3):
        p = run_host(host, fmu, 1000, env())
        assert p.returncode == 0, (p.returncode, p.stderr[-2000:])
        y, at_save, replay, size = p.stdout.split()
        assert float(at_save) == float(replay) and int(size) > 100  # the restored state is the saved one
        assert np.isfinite(float(y))


def fake_home(tmp_path):
    """A PYTHONHOME with this interpreter's standard library and no site-packages: an
    interpreter that does not import numpy by itself."""
    std = Path(sysconfig.get_path("stdlib"))
    home = tmp_path / "home"
    lib = home / "lib" / std.name
    lib.mkdir(parents=True)
    for entry in std.iterdir():
        if entry.name != "site-packages":
            (lib / entry.name).symlink_to(entry)
    return home


def test_environment_rule_in_a_c_host(fmu_dir, host, tmp_path):
    """numpy found by the documented rule (fmus/envfind.py): the build environment recorded in
    the FMU, or FORMATION_PYTHON_ENV; neither: fmi2Instantiate fails with one message that
    says what was looked for, the host exits normally (no crash)."""
    fmu = unpacked(fmu_dir, "AuxDetector", tmp_path)
    home = str(fake_home(tmp_path))
    p = run_host(host, fmu, 50, env(PYTHONHOME=home))  # the recorded build environment
    assert p.returncode == 0, p.stderr[-2000:]
    p = run_host(host, fmu, 50, env(PYTHONHOME=home, FORMATION_PYTHON_ENV=sys.prefix))
    assert p.returncode == 0, p.stderr[-2000:]
    p = run_host(host, fmu, 50, env(PYTHONHOME=home, FORMATION_PYTHON_ENV=str(tmp_path / "nowhere")))
    assert p.returncode == 4, (p.returncode, p.stderr[-2000:])
    assert "does not import numpy" in p.stderr and "FORMATION_PYTHON_ENV=" in p.stderr
    assert "fmi2Instantiate failed" in p.stderr
    # the record names the build environment
    rec = json.loads((fmu[1] / "python_env.json").read_text())
    assert rec["prefix"] == sys.prefix and rec["version"] == f"{sys.version_info[0]}.{sys.version_info[1]}"


def test_c_host_under_valgrind_no_invalid_access(fmu_dir, host, tmp_path):
    if shutil.which("valgrind") is None:
        pytest.fail("valgrind is needed (Debian: valgrind)")
    so, res, guid, vin, vout = unpacked(fmu_dir, "LeaderController", tmp_path)
    e = env(PYTHONMALLOC="malloc")  # valgrind sees Python's own allocations
    e.pop("MALLOC_CHECK_")
    p = subprocess.run(["valgrind", "--leak-check=no", str(host), str(so), str(res), guid, "20",
                        vin, vout], env=e, capture_output=True, text=True, timeout=600)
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
