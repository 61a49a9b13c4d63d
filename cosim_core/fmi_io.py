"""Moving FMI values between Python and an FMU's C interface: per FMI type, the ctypes type
and the conversions, and groups of variables of one type exchanged in one call on arrays
allocated once."""

from __future__ import annotations

import ctypes

from .model import TYPES

CTYPES = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int, "String": ctypes.c_char_p}
FROM_C = {"Real": float, "Integer": int, "Boolean": bool,
           "String": lambda b: b.decode("utf-8", "replace") if b is not None else ""}
TO_C = {"Real": float, "Integer": int, "Boolean": lambda v: 1 if v else 0,
         "String": lambda v: str(v).encode("utf-8")}


def raw(dll, name: str, proto=ctypes.CFUNCTYPE):
    """The C function ``name`` of an FMU's library, called with ctypes objects made once
    (:func:`pointer_args`): no argument types, so no conversion of Python values per call
    (measured: 1.62 us against 1.87 us per fmi2GetReal of a pythonfmu FMU); returns an int."""
    return proto(ctypes.c_int)(ctypes.cast(getattr(dll, name), ctypes.c_void_p).value)


def pointer_args(comp, vr_address: int, n: int, val_address: int) -> tuple:
    """The arguments of fmi2Get/Set<Type>(component, vr[], nvr, value[]) as ctypes objects."""
    return (ctypes.c_void_p(comp), ctypes.c_void_p(vr_address), ctypes.c_size_t(n), ctypes.c_void_p(val_address))


class Group:
    """Variables of one FMI type exchanged in one fmi2Get/fmi2Set call: value references and
    a value array allocated once, and the positions of the variables in the exchanged list.

    ``proto``: ``ctypes.CFUNCTYPE`` (the call releases the GIL, as fmpy's do) or
    ``ctypes.PYFUNCTYPE`` (it keeps it: for FMUs whose code runs in this interpreter)."""

    def __init__(self, dll, comp, kind, direction, vrs, positions, proto=ctypes.CFUNCTYPE):
        self.kind, self.positions, self.n = kind, positions, len(vrs)
        self.vr = (ctypes.c_uint * self.n)(*vrs)
        self.val = (CTYPES[kind] * self.n)()
        self.fn = raw(dll, f"fmi2{direction}{kind}", proto)
        self.args = pointer_args(comp, ctypes.addressof(self.vr), self.n, ctypes.addressof(self.val))
        self.comp = comp
        self.to_c, self.from_c = TO_C[kind], FROM_C[kind]
        self.in_order = positions == list(range(len(positions)))  # the group is the whole list

    def call(self) -> int:
        return self.fn(*self.args)

    def values(self) -> list:
        """The array's values, converted (after a Get call)."""
        if self.kind == "Real":
            return self.val[: self.n]
        conv = self.from_c
        return [conv(x) for x in self.val[: self.n]]


def groups(dll, comp, direction, vrs, kinds, proto=ctypes.CFUNCTYPE) -> list:
    """A :class:`Group` per FMI type present in ``kinds``."""
    out = []
    for kind in TYPES:
        pos = [i for i, k in enumerate(kinds) if k == kind]
        if pos:
            out.append(Group(dll, comp, kind, direction, [vrs[i] for i in pos], pos, proto))
    return out
