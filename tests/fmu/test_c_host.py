"""The built FMUs in a plain C FMI 2.0 host (compiled here with gcc): instantiate, step, the
FMU state calls (get, set, serialize, deserialize, free), terminate, free, dlclose; glibc's
heap checks on (MALLOC_CHECK_=3). The host is not linked to libpython and nothing is
preloaded: the FMU's loader finds a libpython when it loads (fmus/loader.c). Before the
exit-time fix of fmus/native.py this host aborted at exit after the state calls ("free():
corrupted unsorted chunks")."""

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

from cosim_core.component import describe_fmu
from cosim_core.safezip import extract
from fmus.build import MODELS, build_fmus
from fmus.native import real_name, recorded_paths
from fmus.wrapper import has_exit_fix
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


OURS = str(Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME"))


def bare(**extra):
    """A clean environment: nothing tells Python where it or numpy is."""
    e = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "LD_", "FORMATION_"))}
    return dict(e, MALLOC_CHECK_="3", **extra)


def env(**extra):
    """This Python's libpython and environment, named as a C host's user names them."""
    return bare(**{"FORMATION_LIBPYTHON": OURS, "FORMATION_PYTHON_ENV": sys.prefix, **extra})


def mapped(stderr: str) -> list[str]:
    """The libpython files the host had mapped (its "libpython: <file>" lines)."""
    return [os.path.realpath(ln.split(": ", 1)[1]) for ln in stderr.splitlines() if ln.startswith("libpython: ")]


def unpacked(fmu_dir, model, tmp_path):
    d = extract(fmu_dir / f"{model}.fmu", tmp_path / model, what="FMU")
    md, variables = describe_fmu(fmu_dir / f"{model}.fmu")
    so = d / "binaries" / "linux64" / f"{model}.so"
    assert has_exit_fix((so.parent / real_name(model)).read_bytes())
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
    """numpy found by the documented rule (fmus/envfind.py): FORMATION_PYTHON_ENV, or the build
    environment if the build recorded it (--record-env); neither: fmi2Instantiate fails with
    one message that says what was looked for, the host exits normally (no crash)."""
    fmu = unpacked(fmu_dir, "AuxDetector", tmp_path)
    home = str(fake_home(tmp_path))
    p = run_host(host, fmu, 50, env(PYTHONHOME=home))
    assert p.returncode == 0, p.stderr[-2000:]
    # a "%" in the text reaches the host's printf-like logger as text (%n would write memory),
    # and the failure has a category (pythonfmu gives NULL): the loader's relay
    nowhere = str(tmp_path / "no%s%n%where")
    p = run_host(host, fmu, 50, env(PYTHONHOME=home, FORMATION_PYTHON_ENV=nowhere))
    assert p.returncode == 4, (p.returncode, p.stderr[-2000:])
    assert "does not import numpy" in p.stderr and f"FORMATION_PYTHON_ENV={nowhere} has no" in p.stderr
    assert "[c_host_1 4 logStatusFatal] Fatal py exception" in p.stderr and "fmi2Instantiate failed" in p.stderr
    p = run_host(host, fmu, 50, bare(PYTHONHOME=home, FORMATION_LIBPYTHON=OURS))
    assert p.returncode == 4 and "records no build environment (built without --record-env)" in p.stderr, p.stderr
    assert not (fmu[1] / "python_env.json").exists()  # the machine's paths only on request
    recorded = build_fmus(tmp_path / "rec", ["AuxDetector"], record_env=True)["AuxDetector"]
    fmu = unpacked(recorded.parent, "AuxDetector", tmp_path / "rec")
    p = run_host(host, fmu, 50, bare(PYTHONHOME=home, FORMATION_LIBPYTHON=OURS))
    assert p.returncode == 0, p.stderr[-2000:]
    rec = json.loads((fmu[1] / "python_env.json").read_text())
    assert rec["prefix"] == sys.prefix and rec["version"] == f"{sys.version_info[0]}.{sys.version_info[1]}"


def test_fmu_libraries_record_no_folder_and_no_libpython(fmu_dir, tmp_path):
    """readelf (binutils), not this project's ELF reader: no RUNPATH/RPATH, no libpython, no
    absolute path in any library of any FMU; the loader exports pythonfmu's fmi2 functions."""
    if shutil.which("readelf") is None:
        pytest.fail("readelf is needed (Debian: binutils)")
    for model in MODELS:
        d = extract(fmu_dir / f"{model}.fmu", tmp_path / model, what="FMU") / "binaries" / "linux64"
        libs = sorted(d.glob("*.so"))
        assert [p.name for p in libs] == sorted([f"{model}.so", real_name(model)])
        for lib in libs:
            out = subprocess.run(["readelf", "-d", str(lib)], capture_output=True, text=True, check=True).stdout
            entries = [ln for ln in out.splitlines() if "(NEEDED)" in ln or "PATH)" in ln]
            assert entries and not any("PATH)" in ln or "/" in ln or "libpython" in ln for ln in entries), entries
            assert recorded_paths(lib.read_bytes())[1] == []

        def exported(lib):
            out = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True, text=True).stdout
            return {ln.split()[-1] for ln in out.splitlines() if " T fmi2" in ln}
        assert exported(d / f"{model}.so") == exported(d / real_name(model)) and len(exported(d / f"{model}.so")) == 34


def other_libpython() -> str | None:
    """A libpython with this Python's soname on the loader's path (ldconfig's cache) that is
    not this Python's: Debian's libpython3.11 (apt install libpython3.11), which has no numpy."""
    soname = sysconfig.get_config_var("INSTSONAME")
    out = subprocess.run(["ldconfig", "-p"], capture_output=True, text=True).stdout
    for ln in out.splitlines():
        if ln.strip().startswith(soname + " ") and "=>" in ln:
            path = ln.split("=>")[1].strip()
            if os.path.realpath(path) != os.path.realpath(OURS):
                return os.path.realpath(path)
    return None


LAYOUTS = {"venv": "lib/python{v}/site-packages", "conda-pyenv-prefix": "lib/python{v}/site-packages",
           "debian-local": "local/lib/python{v}/dist-packages", "debian-system": "lib/python3/dist-packages"}


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_a_c_host_on_the_systems_libpython_finds_numpy_in_every_layout(fmu_dir, host, tmp_path, layout):
    """The machine's own libpython (Debian's, without numpy), the build environment absent from
    PATH: FORMATION_PYTHON_ENV names an environment in each layout; one libpython is mapped."""
    system = other_libpython()
    if system is None:
        pytest.skip("no second libpython with this soname on the loader's path (Debian: apt install libpython3.11)")
    import numpy

    v = f"{sys.version_info[0]}.{sys.version_info[1]}"
    site = tmp_path / "env" / LAYOUTS[layout].format(v=v)
    site.mkdir(parents=True)
    pkg = Path(numpy.__file__).parent
    for d in (pkg, pkg.parent / "numpy.libs"):
        if d.is_dir():
            (site / d.name).symlink_to(d)
    if layout == "debian-system":  # a Debian prefix of this major.minor has its standard library there
        (tmp_path / "env" / "lib" / f"python{v}").mkdir(exist_ok=True)
    if layout == "venv":
        (tmp_path / "env" / "pyvenv.cfg").write_text("home = /usr/bin\ninclude-system-site-packages = false\n")
    fmu = unpacked(fmu_dir, "FollowerController", tmp_path)
    plain = dict(bare(), PATH="/usr/bin:/bin")
    p = run_host(host, fmu, 200, dict(plain, FORMATION_PYTHON_ENV=str(tmp_path / "env")))
    assert p.returncode == 0, p.stderr[-2000:]
    assert mapped(p.stderr) == [system], p.stderr[-2000:]
    mine = run_host(host, fmu, 200, env())
    assert mine.returncode == 0 and mapped(mine.stderr) == [os.path.realpath(OURS)]
    assert mine.stdout == p.stdout  # the same numbers on either runtime
    assert mine.stdout == p.stdout  # the same numbers on either runtime
    none = run_host(host, fmu, 200, plain)
    assert none.returncode == 4 and "does not import numpy; FORMATION_PYTHON_ENV is not set" in none.stderr


def test_no_libpython_anywhere_is_one_line_from_fmi2instantiate(fmu_dir, host, tmp_path, monkeypatch):
    """A loader for a libpython no machine has (the path a missing libpython takes): the host
    gets NULL from fmi2Instantiate and one line saying what was tried, no crash."""
    import fmus.native as native

    fmu = unpacked(fmu_dir, "Attacker", tmp_path)
    monkeypatch.setattr(native, "libpython_soname", lambda: "libpython9.9.so.1.0")
    real = (fmu[0].parent / real_name("Attacker")).read_bytes()
    fmu[0].write_bytes(native.build_loader("Attacker", real))
    p = run_host(host, fmu, 10, bare(FORMATION_LIBPYTHON=str(tmp_path / "none.so")))
    assert p.returncode == 4 and "fmi2Instantiate failed" in p.stderr, p.stderr
    line = next(ln for ln in p.stderr.splitlines() if "FMU: no" in ln)
    assert "Attacker FMU: no libpython9.9.so.1.0: none in this process; FORMATION_LIBPYTHON: " in line
    assert "FORMATION_PYTHON_ENV is not set; the loader's path: libpython9.9.so.1.0: cannot open" in line


def test_a_python_host_never_maps_a_second_libpython(fmu_dir):
    code = ("import fmpy, sys; fmpy.simulate_fmu(sys.argv[1], stop_time=0.1)\n"
            "print(sorted({l.split()[-1] for l in open('/proc/self/maps') if 'libpython' in l}))")
    p = subprocess.run([sys.executable, "-c", code, str(fmu_dir / "RobotPlant.fmu")], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    expected = [os.path.realpath(OURS)] if sysconfig.get_config_var("Py_ENABLE_SHARED") else []
    assert [os.path.realpath(x) for x in eval(p.stdout.strip().splitlines()[-1])] == expected


def test_c_host_under_valgrind_no_invalid_access(fmu_dir, host, tmp_path):
    if shutil.which("valgrind") is None:
        pytest.fail("valgrind is needed (Debian: valgrind)")
    so, res, guid, vin, vout = unpacked(fmu_dir, "LeaderController", tmp_path)
    e = env(PYTHONMALLOC="malloc")  # valgrind sees Python's own allocations
    e.pop("MALLOC_CHECK_")
    p = subprocess.run(["valgrind", "--leak-check=no", str(host), str(so), str(res), guid, "20",
                        vin, vout], env=e, capture_output=True, text=True, timeout=600)
    # what remains (docs/reference/tests.md, valgrind): reads of uninitialised values inside Py_FinalizeEx's
    # garbage collection, in the interpreter pythonfmu starts and finalizes itself; no access to
    # freed or unallocated memory
    # freed or unallocated memory. Ignored as well: the loader's word-wise strncmp reading past
    # an rpath string while it maps numpy's extension modules (glibc ld.so is_dst, a known
    # valgrind false positive)
    assert p.returncode == 0, p.stderr[-3000:]
    invalid = [b for b in valgrind_errors(p.stderr) if "is_dst (dl-load.c" not in b]
    assert not invalid, invalid[:3]
    assert "ERROR SUMMARY" in p.stderr


# -- FMI 3.0 -------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def host3(tmp_path_factory):
    """The FMI 3.0 host (c_host/host3.c): dlopen and the fmi3 calls only; not linked to libpython."""
    import fmpy

    out = tmp_path_factory.mktemp("c_host3") / "host3"
    subprocess.run(["gcc", "-O1", "-Wall", "-I", str(Path(fmpy.__file__).parent / "c-code"), str(HERE / "host3.c"),
                    "-o", str(out), "-ldl"], check=True)
    assert "libpython" not in subprocess.run(["ldd", str(out)], capture_output=True, text=True).stdout
    return out


def unpacked3(fmu3_dir, model, tmp_path):
    d = extract(fmu3_dir / f"{model}.fmu", tmp_path / f"{model}3", what="FMU")
    md, variables = describe_fmu(fmu3_dir / f"{model}.fmu")
    assert md.fmiVersion == "3.0"
    so = d / "binaries" / "x86_64-linux" / f"{model}.so"
    vin, vout = SIGNALS[model]
    return so, d / "resources", md.guid, str(variables[vin].vr) if vin else "-", str(variables[vout].vr)


@pytest.mark.parametrize("model", list(MODELS))
def test_each_fmi3_fmu_alone_in_a_c_host(fmu_dir, fmu3_dir, host, host3, tmp_path, model):
    """Two instances, 1,000 steps, the state calls across them, terminate, free, dlclose, under
    glibc's heap checks: exit 0, every doStep flag written false, and the numbers of the FMI 2.0
    FMU in the FMI 2.0 host, to the last bit."""
    p = run_host(host3, unpacked3(fmu3_dir, model, tmp_path), 1000, env())
    assert p.returncode == 0, (p.returncode, p.stderr[-2000:])
    y, at_save, replay, size = p.stdout.split()
    assert float(at_save) == float(replay) and int(size) > 100 and mapped(p.stderr) == [os.path.realpath(OURS)]
    two = run_host(host, unpacked(fmu_dir, model, tmp_path), 1000, env())
    assert two.returncode == 0 and two.stdout.split()[:3] == [y, at_save, replay]


def test_fmi3_c_host_under_valgrind_no_invalid_access(fmu3_dir, host3, tmp_path):
    """Instantiate, steps, state get/set/serialize/deserialize/free, terminate, free, dlclose, the
    process's exit: no access to freed or unallocated memory (the same exceptions as the FMI
    2.0 host's test above)."""
    if shutil.which("valgrind") is None:
        pytest.fail("valgrind is needed (Debian: valgrind)")
    so, res, token, vin, vout = unpacked3(fmu3_dir, "LeaderController", tmp_path)
    e = env(PYTHONMALLOC="malloc")
    e.pop("MALLOC_CHECK_")
    p = subprocess.run(["valgrind", "--leak-check=no", str(host3), str(so), str(res), token, "20", vin, vout], env=e,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    invalid = [b for b in valgrind_errors(p.stderr) if "is_dst (dl-load.c" not in b]
    assert not invalid, invalid[:3]
    assert "ERROR SUMMARY" in p.stderr


def test_fmi3_libraries_record_no_folder_and_no_libpython(fmu3_dir, tmp_path):
    """readelf: no RUNPATH/RPATH, no libpython, no absolute path; the loader exports the 75 fmi3
    functions of pythonfmu3's library."""
    for model in MODELS:
        d = extract(fmu3_dir / f"{model}.fmu", tmp_path / model, what="FMU") / "binaries" / "x86_64-linux"
        libs = sorted(d.glob("*.so"))
        assert [p.name for p in libs] == sorted([f"{model}.so", real_name(model)])
        for lib in libs:
            out = subprocess.run(["readelf", "-d", str(lib)], capture_output=True, text=True, check=True).stdout
            entries = [ln for ln in out.splitlines() if "(NEEDED)" in ln or "PATH)" in ln]
            assert entries and not any("PATH)" in ln or "/" in ln or "libpython" in ln for ln in entries), entries

        def exported(lib):
            out = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True, text=True).stdout
            return {ln.split()[-1] for ln in out.splitlines() if " T fmi3" in ln}
        assert exported(d / f"{model}.so") == exported(d / real_name(model)) and len(exported(d / f"{model}.so")) == 75


def test_fmi3_fmu_without_numpy_fails_its_instantiation_with_one_message(fmu3_dir, host3, tmp_path):
    """A Python that does not import numpy (a PYTHONHOME without site-packages) and no
    FORMATION_PYTHON_ENV: fmi3InstantiateCoSimulation returns NULL after one message that says
    what was looked for; the host exits normally."""
    fmu = unpacked3(fmu3_dir, "AuxDetector", tmp_path)
    p = run_host(host3, fmu, 50, env(PYTHONHOME=str(fake_home(tmp_path)), FORMATION_PYTHON_ENV=str(tmp_path / "no")))
    assert p.returncode == 4, (p.returncode, p.stderr[-2000:])
    assert "does not import numpy" in p.stderr and "fmi3InstantiateCoSimulation failed" in p.stderr
