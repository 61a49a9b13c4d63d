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
    base: str = ""  # FMI 3.0: the variable's own type (Float64, UInt16, Binary, ...); "" in FMI 2.0
    array: str = ""  # an element of an FMI 3.0 array: the array's name (this is "<array>[i]")
    index: int = 0  # the element's place in the array, row-major from 0
    size: int = 1  # the number of elements of the array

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
    if md.fmiVersion.startswith("3"):
        return md, _describe3(path, md)
    deps = {}
    for unk in md.outputs:
        deps[unk.variable.name] = None if unk.dependencies is None else tuple(d.name for d in unk.dependencies)
    variables = {}
    for v in md.modelVariables:
        variables[v.name] = VarInfo(v.name, v.type, v.causality, v.variability, v.unit or "",
                                    v.description or "", v.valueReference, deps.get(v.name),
                                    v.initial or "", _start(v))
    return md, variables


# FMI 3.0 types as the master exchanges them: the family of calls a connection joins (an
# integer of any width is an Integer, a Binary value travels as its hex text, as SSP writes it)
FAMILY3 = {"Float64": "Real", "Float32": "Real", "Boolean": "Boolean", "String": "String", "Binary": "String",
           "Enumeration": "Integer", **{f"{s}Int{b}": "Integer" for s in ("", "U") for b in (8, 16, 32, 64)}}


def _describe3(path, md) -> dict:
    """FMI 3.0 variables; an array is its elements, each a variable named ``<array>[i]`` (or
    ``[i,j]``, from 1, row-major), sized by the start values of its dimensions."""
    names = {v.valueReference: v for v in md.modelVariables}
    shape = {}
    for v in md.modelVariables:
        dims = []
        for d in v.dimensions:
            n = d.start if d.start is not None else getattr(d.variable or names.get(d.valueReference), "start", None)
            try:
                dims.append(int(n))
            except (TypeError, ValueError):
                raise SystemDescriptionError(f"{display(path)}: the dimension of {v.name} has no size") from None
        shape[v.name] = tuple(dims)
    deps = {}  # by value reference: an <Alias> of an output has its dependencies
    for unk in md.outputs:
        deps[unk.variable.valueReference] = None if unk.dependencies is None else tuple(
            e for d in unk.dependencies for e in _element_names(d.name, shape[d.name]))
    variables = {}
    for v in md.modelVariables:
        family = FAMILY3.get(v.type)
        if family is None:  # a Clock: not exchanged by this master
            continue
        dims, starts = shape[v.name], _starts3(v)
        size = 1
        for n in dims:
            size *= n
        common = dict(type=family, causality=v.causality, variability=v.variability, unit=v.unit or "",
                      description=v.description or "", vr=v.valueReference, depends=deps.get(v.valueReference),
                      initial=v.initial or "", base=v.type)
        if not dims:
            variables[v.name] = VarInfo(v.name, start=starts[0] if starts else None, **common)
            continue
        for i, name in enumerate(_element_names(v.name, dims)):
            start = starts[i] if len(starts) == size else starts[0] if len(starts) == 1 else None
            variables[name] = VarInfo(name, start=start, array=v.name, index=i, size=size, **common)
    return variables


def elements(variables: dict, name: str) -> list:
    """The variable names that ``name`` stands for: itself, or the elements of the FMI 3.0
    array of that name in order ([] if neither)."""
    if name in variables:
        return [name]
    found = [v for v in variables.values() if v.array == name]
    return [v.name for v in sorted(found, key=lambda v: v.index)]


def _element_names(name: str, dims: tuple) -> list:
    if not dims:
        return [name]
    out = [()]
    for n in dims:
        out = [ix + (k,) for ix in out for k in range(1, n + 1)]
    return [f"{name}[{','.join(map(str, ix))}]" for ix in out]


def _starts3(v) -> list:
    """The start values of an FMI 3.0 variable (an array lists them separated by spaces)."""
    if v.start is None:
        return []
    text = str(v.start)
    family = FAMILY3[v.type]
    if family == "String":
        return [text]  # a String's one start (fmpy gives the first); a Binary's hex text
    out = []
    for item in text.split():
        try:
            out.append(float(item) if family == "Real" else (item in ("true", "1")) if family == "Boolean"
                       else int(item))
        except ValueError:
            return []
    return out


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
