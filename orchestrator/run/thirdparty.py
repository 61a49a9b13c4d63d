"""Run the project's FMUs and systems in third-party masters (cross-checks, not the main path).

- libcosim (the Open Simulation Platform's C++ master, through ``libcosimpy``): an exported
  ``.ssp`` system, stepped at its fixed step, chosen variables recorded after every step.
- ecos (``ecospy``): an exported ``.ssp``, its parameter set ``default`` applied.
- fmpy's SSP runner (``fmpy.ssp.simulation.simulate_ssp``): it applies only a parameter set
  passed to it, so :func:`run_fmpy_ssp` makes one from the components' bindings.
- FMU containers of ``fmu-manipulation-toolbox``: several FMUs and their links packed into one
  FMU that any FMI 2.0 importer runs.
- OMSimulator (OpenModelica's SSP master, its command line) and the FMI Compliance Checker
  (``fmuCheck``), where they are installed: on ``PATH`` or named by ``FORMATION_OMSIMULATOR``
  and ``FORMATION_FMUCHECK``. Both are C/C++ hosts: the FMUs' Python finds numpy through
  ``FORMATION_PYTHON_ENV``, set to this environment unless it is set already.

The Python packages are optional (``pip install formation-cosim[test]``).
"""

from __future__ import annotations

import csv
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from cosim_core.errors import FormationError
from cosim_core.ssp_names import ssp_name


def _isolated(host: str, fn, *args):
    """``fn(*args)`` in a child process of its own (spawned): a third-party host that dies of
    a signal (ecos was seen to segfault in its init once, in a long-lived test process) ends
    in one error naming the host and the signal, never this process."""
    import multiprocessing as mp
    import signal

    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(child, fn, args), name=f"formation {host}", daemon=True)
    proc.start()
    child.close()
    try:
        result = parent.recv()
    except EOFError:
        result = None
    finally:
        proc.join()
        parent.close()
    if proc.exitcode is not None and proc.exitcode < 0:
        raise FormationError(f"{host} died of signal {signal.Signals(-proc.exitcode).name} running {args[0]} "
                             "(a third-party host, in a process of its own)")
    if result is None:
        raise FormationError(f"{host} ended (exit {proc.exitcode}) without a result running {args[0]}")
    ok, value = result
    if not ok:
        raise value
    return value


def _child(conn, fn, args):
    import faulthandler

    faulthandler.enable()  # a crash in the host prints where it happened
    try:
        conn.send((True, fn(*args)))
    except Exception as exc:
        conn.send((False, exc if isinstance(exc, FormationError) else FormationError(f"{type(exc).__name__}: {exc}")))
    finally:
        conn.close()


def run_libcosim(ssp_path, step: float, stop: float, record: list) -> tuple[np.ndarray, np.ndarray]:
    """Simulate ``ssp_path`` in libcosim; returns (time, values) with one column per
    (component, variable) of ``record``, sampled after every step (and at t = 0). In a
    process of its own (:func:`_isolated`). Components are named as in this project or in the
    SSP (``leader.plant`` or ``leader_plant``: the SSP's names have no dots)."""
    return _isolated("libcosim", _run_libcosim, ssp_path, step, stop, _in_ssp(record))


def _in_ssp(record: list) -> list:
    return [(ssp_name(c), v) for c, v in record]


def _run_libcosim(ssp_path, step, stop, record):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    # libcosim counts time in integer nanoseconds
    ex = CosimExecution.from_ssp_file(str(ssp_path), step_size=int(round(step * 1e9)))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    refs = {}
    for comp, var in record:
        idx = ex.slave_index_from_instance_name(comp)
        if idx is None or idx < 0:
            raise FormationError(f"libcosim: no component named '{comp}' in {ssp_path}")
        names = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
        if var not in names:
            raise FormationError(f"libcosim: no variable '{var}' in component '{comp}'")
        refs[(comp, var)] = (idx, names[var])
    n = int(round(stop / step))
    times = np.arange(n + 1) * step
    data = np.zeros((n + 1, len(record)))
    ex.step(1)  # libcosim initialises on the first step; record from there on
    for k in range(1, n + 1):
        for j, key in enumerate(record):
            idx, ref = refs[key]
            data[k, j] = obs.last_real_values(idx, [ref])[0]
        if k < n:
            ex.step(1)
    return times[1:], data[1:]


def _load_tbb() -> None:
    """ecospy's library needs libtbb.so.12; the ``tbb`` wheel puts it in ``sys.prefix/lib``,
    which the dynamic loader does not search: load it first (global symbols)."""
    import ctypes
    import os

    for d in (os.path.join(sys.prefix, "lib"), os.path.join(sys.base_prefix, "lib")):
        path = os.path.join(d, "libtbb.so.12")
        if os.path.exists(path):
            ctypes.CDLL(path, mode=ctypes.RTLD_GLOBAL)
            return


def run_ecos(ssp_path, step: float, stop: float, record: list,
             parameter_set: str = "default") -> tuple[np.ndarray, np.ndarray]:
    """Simulate ``ssp_path`` in ecos (``ecospy``): (time, values) sampled after every step,
    one column per (component, variable) of ``record``. ecos applies only the parameter set
    named here (this project's export gives every component's set the name ``default``). In
    a process of its own (:func:`_isolated`)."""
    return _isolated("ecos", _run_ecos, ssp_path, step, stop, _in_ssp(record), parameter_set)


def _run_ecos(ssp_path, step, stop, record, parameter_set):
    try:
        import ecospy  # noqa: F401
    except OSError:
        _load_tbb()
    from ecospy import EcosSimulation

    sim = EcosSimulation(ssp_path=str(ssp_path), step_size=step)
    try:
        sim.init(parameter_set=parameter_set)
        n = int(round(stop / step))
        data = np.zeros((n, len(record)))
        for k in range(n):
            sim.step()
            for j, (comp, var) in enumerate(record):
                data[k, j] = sim.get_real(f"{comp}::{var}")
        sim.terminate()
    finally:
        sim.free()
    return np.arange(1, n + 1) * step, data


def fmpy_parameter_set(ssp_path):
    """The parameters bound to the components of ``ssp_path`` as one fmpy ``ParameterSet``
    named ``<component>.<parameter>`` with typed values: fmpy's runner applies no binding of
    the SSD itself and sets a Boolean as ``value != 0.0`` (the text "false" would be true).
    fmpy cannot set String variables: a String parameter other than the FMU's start value is
    an error, one equal to it is left out."""
    from fmpy import read_model_description
    from fmpy.ssp.ssd import Parameter, ParameterSet, find_components, read_ssd

    from cosim_core.safezip import extract

    ssd = read_ssd(str(ssp_path))
    out = ParameterSet(name="default")
    with tempfile.TemporaryDirectory(prefix="formation_fmpy_ssp_") as td:
        root = extract(ssp_path, Path(td) / "ssp", what="SSP")
        for comp in find_components(ssd.system):
            starts = {v.name: v.start for v in read_model_description(str(root / comp.source),
                                                                      validate=False).modelVariables}
            for binding in comp.parameterBindings:
                for pset in binding.parameterValues:
                    for p in pset.parameters:
                        value = {"Real": float, "Integer": int, "Boolean": lambda x: x == "true"}.get(
                            p.type, str)(p.value)
                        if p.type == "String":
                            if value != starts.get(p.name):
                                raise FormationError(f"fmpy's SSP runner cannot set the String parameter "
                                                     f"{comp.name}.{p.name} (= {value!r})")
                            continue
                        q = Parameter(name=f"{comp.name}.{p.name}")
                        q.type, q.value = p.type, value
                        out.parameters.append(q)
    return out


def run_fmpy_ssp(ssp_path, step: float, stop: float, record: list) -> tuple[np.ndarray, np.ndarray]:
    """Simulate ``ssp_path`` with fmpy's SSP runner, its parameters applied
    (:func:`fmpy_parameter_set`): (time, values) after every step, one column per
    (component, variable) of ``record``. The runner sets every input to 0 before the first
    step (not to the outputs at the start) and records the values after a step at the
    step's start time: the times returned here are those after the step."""
    from fmpy.ssp.simulation import simulate_ssp

    res = simulate_ssp(str(ssp_path), start_time=0.0, stop_time=stop, step_size=step,
                       parameter_set=fmpy_parameter_set(ssp_path))
    n = int(round(stop / step))
    data = np.column_stack([res[f"{c}.{v}"][:n] for c, v in _in_ssp(record)]).astype(float)
    return np.arange(1, n + 1) * step, data


def _tool(var: str, *names: str) -> str | None:
    """A third-party executable: the one ``var`` names, else the first of ``names`` on PATH."""
    given = os.environ.get(var)
    return shutil.which(given) if given else next((p for p in map(shutil.which, names) if p), None)


def omsimulator() -> str | None:
    return _tool("FORMATION_OMSIMULATOR", "OMSimulator")


def fmucheck() -> str | None:
    return _tool("FORMATION_FMUCHECK", "fmuCheck.linux64", "fmuCheck")


def _c_host_env() -> dict:
    from fmus.envfind import ENV_VAR

    return {**os.environ, ENV_VAR: os.environ.get(ENV_VAR, sys.prefix)}


def _tool_run(name: str, cmd: list) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(cmd, capture_output=True, text=True, env=_c_host_env(), timeout=3600)
    except subprocess.TimeoutExpired:
        raise FormationError(f"{name} did not finish within an hour: {' '.join(cmd)}") from None


def run_omsimulator(ssp_path, step: float, stop: float, record: list) -> tuple[np.ndarray, np.ndarray]:
    """Simulate ``ssp_path`` with OMSimulator's command line: (time, values) after every step,
    one column per (component, variable) of ``record`` (its result columns are named
    ``<model>.<system>.<component>.<variable>``)."""
    exe = omsimulator()
    if exe is None:
        raise FormationError("OMSimulator not found: put it on PATH or set FORMATION_OMSIMULATOR")
    with tempfile.TemporaryDirectory(prefix="formation_oms_") as td:
        res = Path(td) / "result.csv"
        (Path(td) / "tmp").mkdir()
        p = _tool_run("OMSimulator", [exe, "--startTime=0", f"--stopTime={stop!r}", f"--stepSize={step!r}",
                                      "--emitEvents=false", f"--resultFile={res}", f"--tempDir={td}/tmp",
                                      str(ssp_path)])
        if p.returncode != 0 or not res.is_file():
            raise FormationError(f"OMSimulator failed (exit {p.returncode}) on {ssp_path}: "
                                 f"{(p.stdout + p.stderr).strip()[-1500:]}")
        with res.open() as f:
            header = f.readline().strip().split(",")
        cols = []
        for c, v in _in_ssp(record):
            found = [i for i, h in enumerate(header) if h.endswith(f".{c}.{v}")]
            if len(found) != 1:
                raise FormationError(f"OMSimulator: {len(found)} result columns for {c}.{v} in {ssp_path}")
            cols.append(found[0])
        data = np.loadtxt(res, delimiter=",", skiprows=1, usecols=[0, *cols], ndmin=2)
    n = int(round(stop / step))
    # a row per communication point (the last one twice: the final values are emitted again);
    # OMSimulator adds its steps up, so its times are k * step within rounding
    k = np.rint(data[:, 0] / step).astype(int)
    last = {int(i): j for j, i in enumerate(k)}
    if sorted(last) != list(range(n + 1)) or np.abs(data[:, 0] - k * step).max() > 1e-6 * step:
        raise FormationError(f"OMSimulator's result rows are not the {n} steps of {step} s of {ssp_path}")
    return np.arange(1, n + 1) * step, data[[last[i] for i in range(1, n + 1)], 1:]


def run_fmucheck(fmu, stop: float, step: float) -> dict:
    """The FMI Compliance Checker on one FMU, as a co-simulation from 0 to ``stop``: its exit
    status, the warnings and errors the FMU and the checker reported, and whether the
    simulation reached ``stop``."""
    exe = fmucheck()
    if exe is None:
        raise FormationError("fmuCheck not found: put it on PATH or set FORMATION_FMUCHECK")
    with tempfile.TemporaryDirectory(prefix="formation_fmucheck_") as td:
        log = Path(td) / "check.log"
        p = _tool_run("fmuCheck", [exe, "-k", "cs", "-s", repr(stop), "-h", repr(step), "-n", "0", "-o",
                                   str(Path(td) / "out.csv"), "-e", str(log), "-t", td, str(fmu)])
        text = log.read_text(errors="replace") if log.is_file() else p.stdout + p.stderr

    def count(pattern):
        m = re.search(pattern, text)
        return int(m.group(1)) if m else None
    return {"exit": p.returncode, "fmu_reported": count(r"(\d+) warning\(s\) and error\(s\)"),
            "warnings": count(r"(\d+) Warning\(s\)"), "errors": count(r"(\d+) Error\(s\)"),
            "finished": f"Simulation finished successfully at time {stop:g}" in text, "log": text[-1500:]}


def run_in(host: str, ssp_path, step: float, stop: float, record: list):
    """(time, values) of ``ssp_path`` run in ``host``: one of :data:`HOSTS`."""
    runners = {"libcosim": run_libcosim, "ecos": run_ecos, "fmpy-ssp": run_fmpy_ssp, "omsimulator": run_omsimulator}
    if host not in runners:
        raise FormationError(f"unknown host {host!r} (known: {', '.join(runners)})")
    return runners[host](ssp_path, step, stop, record)


HOSTS = ("libcosim", "ecos", "fmpy-ssp", "container", "omsimulator")  # container: run_container (needs the System)


def installed_hosts() -> list[str]:
    """The hosts of :data:`HOSTS` that can run here (OMSimulator only where it is installed)."""
    return [h for h in HOSTS if h != "omsimulator" or omsimulator() is not None]


def _start_text(value) -> str:
    """A start value as fmucontainer reads it (Booleans as true/false)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


def run_container(system, step: float, stop: float, record: list, work) -> tuple[np.ndarray, np.ndarray]:
    """Pack every component of ``system`` (one FMU file each) and its connections into one
    FMU container, simulate it with ``fmpy.simulate_fmu``: (time, values) after every step,
    one column per (component, variable) of ``record``."""
    import fmpy

    files = {name: f"{ssp_name(name)}.fmu" for name in system.components}
    for c in system.connections:
        if c.transform is not None:
            raise FormationError(f"an FMU container cannot transform the connection {c.src} -> {c.dst}")
    links = [((files[c.src[0]], c.src[1]), (files[c.dst[0]], c.dst[1])) for c in system.connections]
    start = {(files[n], k): v for n, spec in system.components.items() for k, v in spec.parameters.items()}
    container = build_container({files[n]: spec.source for n, spec in system.components.items()}, links,
                                [(files[c], v) for c, v in record], start, Path(work) / "system.fmu", step)
    res = fmpy.simulate_fmu(str(container), stop_time=stop, step_size=step, output_interval=step)
    names = [f"{files[c][:-4]}_{v}" for c, v in record]
    n = int(round(stop / step))
    data = np.column_stack([res[k][1:n + 1] for k in names]).astype(float)
    return np.arange(1, n + 1) * step, data


def build_container(fmus: dict, links: list, outputs: list, start_values: dict, dest, step: float) -> Path:
    """Pack FMUs into one container FMU with fmu-manipulation-toolbox.

    ``fmus``: file name -> path; ``links``: ((fmu, port), (fmu, port)); ``outputs``: (fmu, port)
    exposed by the container; ``start_values``: (fmu, port) -> value.
    """
    dest = Path(dest)
    work = dest.parent / f"{dest.stem}_container"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    for name, path in fmus.items():
        shutil.copy(path, work / name)
    desc = work / f"{dest.stem}.csv"
    with open(desc, "w", newline="") as f:
        w = csv.writer(f, delimiter=";")
        w.writerow(["rule", "from_fmu", "from_port", "to_fmu", "to_port"])
        for name in fmus:
            w.writerow(["FMU", name, "", "", ""])
        for (a, pa), (b, pb) in links:
            w.writerow(["LINK", a, pa, b, pb])
        for a, pa in outputs:
            w.writerow(["OUTPUT", a, pa, "", f"{Path(a).stem}_{pa}"])
        for (a, pa), value in start_values.items():
            w.writerow(["START", a, pa, _start_text(value), ""])
    exe = shutil.which("fmucontainer") or str(Path(sys.executable).parent / "fmucontainer")
    proc = subprocess.run([exe, "-container", f"{desc.name}:{step}", "-fmu-directory", str(work)],
                          capture_output=True, text=True)
    built = work / f"{dest.stem}.fmu"
    if proc.returncode != 0 or not built.is_file():
        raise FormationError(f"fmucontainer failed ({proc.returncode}): {proc.stdout[-2000:]} {proc.stderr[-2000:]}")
    shutil.move(built, dest)
    return dest
