"""The variable table of this project's FMUs and what is derived from it once per class:
names, slots, feedthrough parts, and the plans of a master's get/set calls (slices of the
value list). Pure Python, bundled with :mod:`fmus.slave` into every FMU."""

from __future__ import annotations

import json
import operator
from dataclasses import dataclass

CAST = {"Real": float, "Integer": int, "Boolean": bool, "String": str}


@dataclass(frozen=True)
class Var:
    """One FMU variable. ``depends``: for an output, the inputs it depends on directly
    (direct feedthrough); ``None`` means none."""

    name: str
    causality: str  # "parameter", "input", "output"
    start: object = 0.0
    unit: str = ""
    description: str = ""
    type: str = "Real"
    depends: tuple | None = None
    tunable: bool = False


def P(name, start, unit="", description="", type=None, tunable=False):  # noqa: N802 - table shorthand
    """A parameter (type inferred from the start value)."""
    t = type or {bool: "Boolean", int: "Integer", str: "String"}.get(start.__class__, "Real")
    return Var(name, "parameter", start, unit, description, t, None, tunable)


def In(name, start=0.0, unit="", description="", type="Real"):  # noqa: N802
    return Var(name, "input", start, unit, description, type)


def Out(name, start=0.0, unit="", description="", type="Real", depends=None):  # noqa: N802
    return Var(name, "output", start, unit, description, type, tuple(depends) if depends else None)


def array(prefix, n, factory, names=None, **kw):
    """Variables ``prefix[1]`` .. ``prefix[n]`` (1-based, as Modelica tools export arrays)."""
    return [factory(f"{prefix}[{i + 1}]", **{**kw, "description": f"{kw.get('description', '')} "
                                                                  f"{names[i] if names else i + 1}".strip()})
            for i in range(n)]


class Slots:
    """Named positions in an FMU's value list (a variable's position is its value reference):
    an int for one variable, a slice for consecutive ones (checked when the class is made)."""

    def __init__(self, table: dict, index: dict, model: str):
        for key, names in table.items():
            if isinstance(names, str):
                setattr(self, key, index[names])
                continue
            pos = [index[n] for n in names]
            if pos != list(range(pos[0], pos[0] + len(pos))):
                raise TypeError(f"{model}: slot {key!r}: variables {names} are not consecutive in VARS")
            setattr(self, key, slice(pos[0], pos[-1] + 1))


def layout(model: str, VARS, slots: dict, PARTS: dict, split: bool) -> dict:  # noqa: N803 (class attributes)
    """Names, slots, the positions of Real outputs (all, state-only) and of settable Real
    variables, the parts (method, outputs), which parts an input makes stale and which part
    computes an output."""
    names = [var.name for var in VARS]
    index = {n: i for i, n in enumerate(names)}
    if len(index) != len(names):
        raise TypeError(f"{model}: a variable name appears twice in VARS")
    real_out = [i for i, var in enumerate(VARS) if var.causality == "output" and var.type == "Real"]
    ft_out = [i for i, var in enumerate(VARS) if var.causality == "output" and var.depends is not None]
    ins = [i for i, var in enumerate(VARS) if var.causality != "output"]
    if PARTS:  # multi-part models compute their state-only outputs apart
        if not split:
            raise TypeError(f"{model}: PARTS needs SPLIT")
        parts = [(method, [index[n] for n in outs]) for method, _, outs in PARTS.values()]
        part_in = {i: tuple(p for p, (_, p_ins, _) in enumerate(PARTS.values()) if names[i] in p_ins) for i in ins}
        for i in ins:  # parameters (and inputs no part reads) make every part stale
            part_in[i] = part_in[i] or tuple(range(len(parts)))
        if sorted(i for _, outs in parts for i in outs) != ft_out:
            raise TypeError(f"{model}: PARTS must cover each feedthrough output once")
    else:
        parts = [(None, ft_out)]
        part_in = {i: (0,) for i in ins}
    return {
        "names": names,
        "slots": Slots(slots, index, model),
        "state_only": frozenset(i for i, var in enumerate(VARS) if var.causality != "output" or var.depends is None),
        "real": frozenset(i for i, var in enumerate(VARS) if var.type == "Real"),
        "settable": frozenset(i for i, var in enumerate(VARS) if var.type == "Real" and var.causality != "output"),
        "real_out": real_out,
        "real_state_out": [i for i in real_out if VARS[i].depends is None],
        "parts": parts, "part_in": part_in,
        "part_out": {i: p for p, (_, outs) in enumerate(parts) for i in outs},
    }


def runs(vrs) -> list:
    """[(first vr, end vr, first position in the call)] of the consecutive runs in vrs."""
    out = []
    for j, vr in enumerate(vrs):
        if out and vr == out[-1][1]:
            out[-1][1] += 1
        else:
            out.append([vr, vr + 1, j])
    return [tuple(r) for r in out]


def read_plan(lay: dict, vrs, split: bool) -> tuple:
    """(read: value list -> the values of vrs, whether the state-only outputs must be fresh,
    the parts to bring up to date) of a get call; raises TypeError for a non-Real reference."""
    bad = [vr for vr in vrs if vr not in lay["real"]]
    if bad:
        raise TypeError(f"value references {bad} are not Real variables")
    rs = runs(vrs)
    if not rs:
        read = lambda fv: []  # noqa: E731
    elif len(rs) == 1:
        read = operator.itemgetter(slice(rs[0][0], rs[0][1]))
    elif len(rs) == 2:
        (a, b, _), (c, d, _) = rs
        read = lambda fv: fv[a:b] + fv[c:d]  # noqa: E731
    else:
        pick = operator.itemgetter(*vrs)
        read = lambda fv: list(pick(fv))  # noqa: E731
    state = any(vr in lay["state_only"] for vr in vrs)
    parts = sorted({lay["part_out"][vr] for vr in vrs if vr in lay["part_out"]})
    if not split and (state or parts):  # one compute for everything
        state, parts = False, [0]
    if len(lay["parts"]) == 1 and parts:  # compute() does the state-only outputs too
        state = False
    return read, state, tuple(parts)


def write_plan(lay: dict, vrs) -> tuple:
    """(the one run's (slice, parts) or None, every run's (slice of the values, slice of the
    call's values, parts)) of a set call; raises TypeError for a reference not settable."""
    bad = [vr for vr in vrs if vr not in lay["settable"]]
    if bad:
        raise TypeError(f"value references {bad} are not Real inputs or parameters")
    part_in = lay["part_in"]
    rs = []  # consecutive references that make the same parts stale
    for j, vr in enumerate(vrs):
        if rs and vr == rs[-1][1] and part_in[vr] == rs[-1][3]:
            rs[-1][1] += 1
        else:
            rs.append([vr, vr + 1, j, part_in[vr]])
    return ((slice(rs[0][0], rs[0][1]), rs[0][3]) if len(rs) == 1 else None,
            tuple((slice(a, b), slice(j, j + b - a), parts) for a, b, j, parts in rs))


# pythonfmu keeps the object _get_fmu_state returns as the fmi2FMUstate and serializes it with
# these (JSON); bytes a host hands back may be anything, so decoding never raises: an
# unreadable state becomes a marker that _set_fmu_state reports
def state_to_bytes(state) -> bytes:
    try:
        return json.dumps(state).encode("utf-8")
    except BaseException as exc:
        return json.dumps({"invalid": f"{type(exc).__name__}: {exc}"}).encode("utf-8")


def state_from_bytes(data: bytes):
    try:
        state = json.loads(bytes(data).decode("utf-8"))
        return state if isinstance(state, dict) else {"invalid": "serialized FMU state is not an object"}
    except BaseException as exc:
        return {"invalid": f"serialized FMU state unreadable ({type(exc).__name__}: {exc})"}
