"""Moving values between Python and an FMI 3.0 FMU: per FMI 3.0 type, the C type of its
fmi3Get/fmi3Set functions and the conversions; groups of variables of one type exchanged in one
call on arrays allocated once, where a variable may be an element of an array.

An FMI 3.0 array is set and read whole (``nValues`` is the sum of the arrays' sizes): a group
keeps the values of every array it names, so setting some elements sets the others to the
values they had (their start values until then)."""

from __future__ import annotations

import ctypes

# the C type of each FMI 3.0 type's values (an Enumeration goes through fmi3Get/SetInt64)
CTYPES3 = {"Float64": ctypes.c_double, "Float32": ctypes.c_float, "Boolean": ctypes.c_bool,
           "String": ctypes.c_char_p, "Binary": ctypes.c_void_p, "Enumeration": ctypes.c_int64,
           "Int8": ctypes.c_int8, "UInt8": ctypes.c_uint8, "Int16": ctypes.c_int16, "UInt16": ctypes.c_uint16,
           "Int32": ctypes.c_int32, "UInt32": ctypes.c_uint32, "Int64": ctypes.c_int64, "UInt64": ctypes.c_uint64}


def call_name(base: str) -> str:
    return "Int64" if base == "Enumeration" else base


def _to_c(base):
    if base in ("Float64", "Float32"):
        return float
    if base == "Boolean":
        return bool
    if base == "String":
        return lambda v: str(v).encode("utf-8")
    return int


def _from_c(base):
    if base in ("Float64", "Float32"):
        return float
    if base == "Boolean":
        return bool
    if base == "String":
        return lambda b: b.decode("utf-8", "replace") if b is not None else ""
    return int


class Group3:
    """Variables of one FMI 3.0 type exchanged in one fmi3Get<Type>/fmi3Set<Type> call.

    ``infos``: the VarInfo of each exchanged variable (an array element or a scalar), in the
    order of the exchanged list; ``positions``: their places in that list. ``proto``:
    ``ctypes.CFUNCTYPE`` (the call releases the GIL) or ``ctypes.PYFUNCTYPE``."""

    def __init__(self, dll, comp, base, direction, infos, positions, proto=ctypes.CFUNCTYPE):
        self.base, self.positions, self.direction = base, list(positions), direction
        vrs, offset, self._sizes, total = [], {}, {}, 0
        for v in infos:  # each variable (an array: once) in the order first named
            if v.vr not in offset:
                offset[v.vr], self._sizes[v.vr], total = total, v.size, total + v.size
                vrs.append(v.vr)
        slots = [offset[v.vr] + v.index for v in infos]
        self.slots, self.n_vr = slots, len(vrs)
        self.n_values = total
        self.vr = (ctypes.c_uint32 * max(1, self.n_vr))(*vrs)
        self.val = (CTYPES3[base] * max(1, self.n_values))()
        self.plain = slots == list(range(len(slots))) and len(slots) == self.n_values  # the whole buffer, in order
        self.to_c, self.from_c = _to_c(base), _from_c(base)
        name = f"fmi3{direction}{call_name(base)}"
        if base == "Binary":
            self.sizes = (ctypes.c_size_t * max(1, self.n_values))()
            self._keep = [b""] * self.n_values  # the bytes the pointers of a set point into
            self.fn = proto(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p,
                            ctypes.c_void_p, ctypes.c_size_t)(ctypes.cast(getattr(dll, name), ctypes.c_void_p).value)
            self.args = (comp, ctypes.addressof(self.vr), self.n_vr, ctypes.addressof(self.sizes),
                         ctypes.addressof(self.val), self.n_values)
        else:
            self.fn = proto(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p,
                            ctypes.c_size_t)(ctypes.cast(getattr(dll, name), ctypes.c_void_p).value)
            self.args = (comp, ctypes.addressof(self.vr), self.n_vr, ctypes.addressof(self.val), self.n_values)
        self.infos = infos

    def fill(self, values_by_vr: dict) -> None:
        """The buffer's values for the elements this group does not set (a set of some elements of
        an array sets the whole array): ``{vr: [value per element]}``."""
        at = 0
        for i in range(self.n_vr):
            vr = self.vr[i]
            for k, x in enumerate(values_by_vr.get(vr, [])):
                if x is not None and k < self._sizes[vr]:
                    self._put(at + k, x)
            at += self._sizes[vr]

    def _put(self, slot, value):
        if self.base == "Binary":
            data = bytes.fromhex(value) if isinstance(value, str) else bytes(value)
            self._keep[slot] = data
            self.sizes[slot] = len(data)
            self.val[slot] = ctypes.cast(ctypes.c_char_p(data), ctypes.c_void_p).value
        else:
            self.val[slot] = self.to_c(value)

    def set(self, values) -> int:
        """fmi3Set<Type> with the exchanged list's values at this group's positions."""
        if self.plain and self.base == "Float64":
            self.val[: self.n_values] = values if len(self.positions) == len(values) else \
                [values[p] for p in self.positions]
        else:
            for slot, p in zip(self.slots, self.positions):
                self._put(slot, values[p])
        return self.fn(*self.args)

    def get(self) -> int:
        return self.fn(*self.args)

    def values(self) -> list:
        """The exchanged variables' values (after :meth:`get`), in this group's order."""
        if self.base == "Float64" and self.plain:
            return self.val[: self.n_values]
        if self.base == "Binary":
            return [ctypes.string_at(self.val[s], self.sizes[s]).hex() if self.val[s] else "" for s in self.slots]
        conv = self.from_c
        return [conv(self.val[s]) for s in self.slots]


def groups3(dll, comp, direction, infos, proto=ctypes.CFUNCTYPE) -> list:
    """A :class:`Group3` per FMI 3.0 type present in ``infos`` (VarInfo, in exchange order)."""
    out, seen = [], []
    for v in infos:
        if v.base not in seen:
            seen.append(v.base)
    for base in seen:
        pos = [i for i, v in enumerate(infos) if v.base == base]
        out.append(Group3(dll, comp, base, direction, [infos[i] for i in pos], pos, proto))
    return out
