"""FMI 2.0 co-simulation FMUs written in C (``c_fmus/``), built by the tests with gcc: FMUs
that this project did not write with pythonfmu, for the generic master.

Each model's variables are declared once here; the modelDescription.xml is generated from
them and the value references match the C enums (value reference = index in its type).
"""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import fmpy

HERE = Path(__file__).resolve().parent / "c_fmus"
HEADERS = Path(fmpy.__file__).resolve().parent / "c-code"

# name, type, vr, causality, variability, start (None: calculated), description
MODELS = {
    "FirstOrder": {
        "guid": "{5a0c1f7e-first-order-0001}",
        "experiment": (0.0, 2.0, 0.01),
        "variables": [
            ("x0", "Real", 0, "parameter", "fixed", 0.0, "initial value of y"),
            ("T", "Real", 1, "parameter", "fixed", 1.0, "time constant [s]"),
            ("k", "Real", 2, "parameter", "fixed", 1.0, "static gain"),
            ("u", "Real", 3, "input", "continuous", 0.0, "input"),
            ("y", "Real", 4, "output", "continuous", None, "output (state)"),
        ],
        "depends": {"y": []},
    },
    "Gain": {
        "guid": "{5a0c1f7e-gain-0002}",
        "experiment": (0.0, 1.0, 0.01),
        "variables": [
            ("k", "Real", 0, "parameter", "fixed", 2.0, "gain"),
            ("b", "Real", 1, "parameter", "fixed", 0.0, "offset"),
            ("u", "Real", 2, "input", "continuous", 0.0, "input"),
            ("y", "Real", 3, "output", "continuous", None, "k u + b (direct feedthrough)"),
        ],
        "depends": {"y": ["u"]},
    },
    "Counter": {
        "guid": "{5a0c1f7e-counter-0003}",
        "experiment": (0.0, 1.0, 0.1),
        "variables": [
            ("ratio", "Real", 0, "output", "discrete", None, "count / period"),
            ("inc", "Integer", 0, "input", "discrete", 1, "added to count each step"),
            ("period", "Integer", 1, "parameter", "fixed", 3, "tick period"),
            ("count", "Integer", 2, "output", "discrete", None, "the count"),
            ("enable", "Boolean", 0, "input", "discrete", True, "count only when true"),
            ("tick", "Boolean", 1, "output", "discrete", None, "count is a multiple of period"),
            ("label", "String", 0, "parameter", "fixed", "counter", "text prefix"),
            ("text", "String", 1, "output", "discrete", None, "<label>:<count>"),
        ],
        "depends": {"ratio": [], "count": [], "tick": [], "text": []},
    },
    "Stopper": {
        "guid": "{5a0c1f7e-stopper-0004}",
        "experiment": (0.0, 5.0, 0.01),
        "variables": [
            ("stop_at", "Real", 0, "parameter", "fixed", 1.0, "the FMU asks to end the simulation here [s]"),
            ("u", "Real", 1, "input", "continuous", 1.0, "integrated input"),
            ("y", "Real", 2, "output", "continuous", None, "time reached"),
            ("integral", "Real", 3, "output", "continuous", None, "integral of u"),
            ("steps", "Integer", 0, "output", "discrete", None, "steps taken"),
        ],
        "depends": {"y": [], "integral": [], "steps": []},
    },
}


def _start(vtype, value):
    if vtype == "Boolean":
        return "true" if value else "false"
    return repr(value) if vtype == "Real" else str(value)


def model_description(name: str) -> str:
    spec = MODELS[name]
    t0, t1, h = spec["experiment"]
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="{spec["guid"]}" '
             f'generationTool="formation-cosim tests (C)" variableNamingConvention="flat" numberOfEventIndicators="0">',
             f'  <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true"/>',
             f'  <DefaultExperiment startTime="{t0}" stopTime="{t1}" stepSize="{h}"/>',
             "  <ModelVariables>"]
    index = {}
    for i, (vname, vtype, vr, caus, var, start, desc) in enumerate(spec["variables"], start=1):
        index[vname] = i
        initial = ' initial="exact"' if caus == "parameter" else (' initial="calculated"' if start is None else "")
        lines.append(f'    <ScalarVariable name="{vname}" valueReference="{vr}" causality="{caus}" '
                     f'variability="{var}"{initial} description={quoteattr(desc)}>')
        attr = f' start={quoteattr(_start(vtype, start))}' if start is not None else ""
        lines.append(f"      <{vtype}{attr}/>")
        lines.append("    </ScalarVariable>")
    lines += ["  </ModelVariables>", "  <ModelStructure>", "    <Outputs>"]
    for out, deps in spec["depends"].items():
        d = " ".join(str(index[x]) for x in deps)
        lines.append(f'      <Unknown index="{index[out]}" dependencies="{d}"/>')
    lines += ["    </Outputs>", "    <InitialUnknowns>"]
    for out in spec["depends"]:
        lines.append(f'      <Unknown index="{index[out]}"/>')
    lines += ["    </InitialUnknowns>", "  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(lines)


def build(name: str, dest) -> Path:
    """Compile ``c_fmus/<name>.c`` and pack ``<dest>/<name>.fmu``."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    so = dest / f"{name}.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-Wall", "-Werror", "-Wno-unused-parameter",
                    f"-I{HEADERS}", "-o", str(so), str(HERE / f"{name}.c"), "-lm"], check=True,
                   capture_output=True, text=True)
    fmu = dest / f"{name}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", model_description(name))
        z.write(so, f"binaries/linux64/{name}.so")
        z.write(HERE / f"{name}.c", f"sources/{name}.c")
        z.write(HERE / "fmu_base.h", "sources/fmu_base.h")
    so.unlink()
    return fmu


def build_all(dest) -> dict:
    return {name: build(name, dest) for name in MODELS}
