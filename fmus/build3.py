"""What an FMI 3.0 build of the project's FMUs does differently from the FMI 2.0 one
(:mod:`fmus.build`): the same model sources and adapter, staged with ``fmus/flavour.py`` at
``FMI = 3`` and built with pythonfmu3's builder; the modelDescription completed the FMI 3.0
way; pythonfmu3's library replaced by the one compiled here from its sources with checked fixes
(:mod:`fmus.wrapper3`).
"""

from __future__ import annotations

from pathlib import Path
from xml.etree import ElementTree as ET

FLAVOUR_LINE = ("FMI = 2\n", "FMI = 3\n")  # fmus/flavour.py as an FMI 3.0 build stages it
BINARIES = "binaries/x86_64-linux"

# the FMI 2.0 entry module's prelude, and the class pythonfmu3 looks for: it finds it by reading
# the module's text for "class <Name>(... Fmi3Slave ...):" (findClassName in PySlaveInstance.cpp)
SCRIPT_TAIL = '''
from pythonfmu3 import Fmi3Slave  # noqa: E402


class {model}(_Impl, Fmi3Slave):
    """pythonfmu3 finds the class by its text: a class of this module whose bases name Fmi3Slave."""
'''

CO_SIMULATION = {  # every attribute, as the FMI 2.0 FMUs declare them (pythonfmu3 writes one value for all)
    "needsExecutionTool": "true", "canBeInstantiatedOnlyOncePerProcess": "false",
    "canGetAndSetFMUState": "true", "canSerializeFMUState": "true",
    "canHandleVariableCommunicationStepSize": "true",
}


def stage_flavour(core: Path) -> None:
    """The staged ``flavour.py`` at FMI 3.0 (the line must be there exactly once)."""
    path = core / "flavour.py"
    text = path.read_text()
    old, new = FLAVOUR_LINE
    if text.count(old) != 1:
        raise RuntimeError(f"fmus/flavour.py: {old.strip()!r} is expected once")
    path.write_text(text.replace(old, new))


def _entries(table: dict, name: str) -> list:
    """The table's variables an FMI 3.0 variable stands for: itself, or an array's elements."""
    if name in table:
        return [table[name]]
    out, i = [], 1
    while f"{name}[{i}]" in table:
        out.append(table[f"{name}[{i}]"])
        i += 1
    return out


def complete(root: ET.Element, table: dict, token: str) -> None:
    """The FMI 3.0 modelDescription of pythonfmu3 completed in place: the instantiation token,
    the CoSimulation capabilities, units on the variables, each output's direct dependencies
    by value reference (the inputs it reads, an array's if any element of it; none: it depends
    on the state only)."""
    root.set("instantiationToken", token)
    cs = root.find("CoSimulation")
    for k, v in CO_SIMULATION.items():
        cs.set(k, v)
    vr_of = {}
    for el in root.find("ModelVariables"):
        name = el.get("name")
        vr_of[name] = el.get("valueReference")
        units = {v.unit for v in _entries(table, name)}  # an array has one unit, if its elements share it
        if len(units) == 1 and "" not in units and el.tag == "Float64":
            el.set("unit", units.pop())

    def vr_of_input(d):  # an element of an array input is the array's reference
        return vr_of[d] if d in vr_of else vr_of[d[: d.rindex("[")]]
    by_vr = {vr: name for name, vr in vr_of.items()}
    for unk in root.find("ModelStructure").findall("Output"):
        deps = {vr_of_input(d) for var in _entries(table, by_vr[unk.get("valueReference")]) for d in var.depends or ()}
        unk.set("dependencies", " ".join(sorted(deps, key=int)))
        if deps:
            unk.set("dependenciesKind", " ".join("dependent" for _ in deps))
