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


def complete(root: ET.Element, table: dict, token: str) -> None:
    """The FMI 3.0 modelDescription of pythonfmu3 completed in place: the instantiation token,
    the CoSimulation capabilities, units on the variables, each output's direct dependencies
    by value reference (the inputs it reads; none: it depends on the state only)."""
    root.set("instantiationToken", token)
    cs = root.find("CoSimulation")
    for k, v in CO_SIMULATION.items():
        cs.set(k, v)
    vr_of = {}
    for el in root.find("ModelVariables"):
        name = el.get("name")
        vr_of[name] = el.get("valueReference")
        var = table.get(name)
        if var is not None and var.unit and el.tag == "Float64":
            el.set("unit", var.unit)
    structure = root.find("ModelStructure")
    by_vr = {vr: name for name, vr in vr_of.items()}
    for unk in structure.findall("Output"):
        var = table[by_vr[unk.get("valueReference")]]
        unk.set("dependencies", " ".join(vr_of[d] for d in sorted(var.depends or (), key=lambda d: int(vr_of[d]))))
        unk.set("dependenciesKind", " ".join("dependent" for _ in (var.depends or ())))
        if not unk.get("dependenciesKind"):
            del unk.attrib["dependenciesKind"]
