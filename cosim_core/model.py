"""What a master knows of an FMU from its model description: variables (name, type,
causality, variability, unit, value reference, direct dependencies, start) and the checks
made before anything is loaded."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from fmpy import read_model_description

from .context import CONTEXT
from .errors import SystemDescriptionError
from .safezip import check_fmu_archive, display


@dataclass(frozen=True)
class VarInfo:
    """What the master needs to know of one variable of a component."""

    name: str
    type: str  # Real, Integer, Boolean, String
    causality: str  # input, output, parameter, local, ...
    variability: str
    unit: str
    description: str
    vr: int
    depends: tuple | None  # outputs: names of inputs with direct feedthrough; None = all inputs
    initial: str = ""  # exact, approx, calculated ("" when the FMU does not say)
    start: object = None  # the start value of the model description (None when there is none)

    @property
    def settable(self) -> bool:
        """Can be given a value before initialisation (FMI 2.0: parameters, inputs and the
        variables with an exact or approximate start value, never constants)."""
        return self.variability != "constant" and (
            self.causality in ("parameter", "input") or self.initial in ("exact", "approx"))


# how each FMI 2.0 type is called and held: (fmpy getter/setter suffix, ctypes type)
TYPES = ("Real", "Integer", "Boolean", "String")


def fmi_type(vtype: str) -> str:
    """The FMI function family of a variable type (an Enumeration is an Integer)."""
    return "Integer" if vtype == "Enumeration" else vtype


def describe_fmu(path) -> tuple[object, dict]:
    """(model description, name -> VarInfo) of an FMU file; read once per file version (a
    formation has hundreds of instances of a few FMUs)."""
    path = str(path)
    p = Path(path)
    if not p.is_file():
        raise SystemDescriptionError(f"FMU file not found: {display(path)}")
    st = p.stat()
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns)
    described = CONTEXT.described
    if key not in described:
        described[key] = _describe(path)
    md, variables = described[key]
    return md, dict(variables)


def _describe(path):
    check_fmu_archive(path)
    try:
        md = read_model_description(path, validate=False)
    except Exception as exc:
        raise SystemDescriptionError(f"{display(path)}: not a readable FMU ({exc})") from None
    deps = {}
    for unk in md.outputs:
        deps[unk.variable.name] = None if unk.dependencies is None else tuple(d.name for d in unk.dependencies)
    variables = {}
    for v in md.modelVariables:
        variables[v.name] = VarInfo(v.name, v.type, v.causality, v.variability, v.unit or "",
                                    v.description or "", v.valueReference, deps.get(v.name),
                                    v.initial or "", _start(v))
    return md, variables


def _start(v):
    if v.start is None:
        return None
    try:
        if v.type == "Real":
            return float(v.start)
        if v.type in ("Integer", "Enumeration"):
            return int(v.start)
        if v.type == "Boolean":
            return v.start in (True, "true", "1", 1)
    except (TypeError, ValueError):
        return None
    return str(v.start)
