"""The non-Real calls of :class:`fmus.slave.LawSlave` (Integer, Boolean, String, and their FMI
3.0 names): by value reference, each value through its variable's getter or setter. Bundled
with the adapter into every FMU."""

from __future__ import annotations

from fmus.flavour import Boolean, Causality, Integer, String


class TypedIO:
    """A mixin of :class:`fmus.slave.LawSlave`: nothing leaves these methods (see its FMI
    boundary); a failure is logged through ``_fail`` and a value of the shape asked for returned."""

    def _typed_get(self, where, cls, cast, default, vrs):
        try:
            out = []
            for vr in vrs:
                var = self.vars.get(vr)
                if not isinstance(var, cls):
                    raise TypeError(f"value reference {vr} is not a {cls.__name__} variable")
                out.append(cast(var.getter()))
            return out
        except BaseException as exc:
            self._fail(where, self.t, exc)
            return [default] * len(vrs)

    def _typed_set(self, where, cls, vrs, values):
        try:
            for vr, x in zip(vrs, values):
                var = self.vars.get(vr)
                if not isinstance(var, cls) or var.causality == Causality.output or var.setter is None:
                    raise TypeError(f"value reference {vr} is not a settable {cls.__name__} variable")
                var.setter(x)
        except BaseException as exc:
            self._fail(where, self.t, exc)

    def get_integer(self, vrs):
        return self._typed_get("getInteger", Integer, int, 0, vrs)

    def get_boolean(self, vrs):
        return self._typed_get("getBoolean", Boolean, bool, False, vrs)

    def get_string(self, vrs):
        return self._typed_get("getString", String, str, "", vrs)

    def set_integer(self, vrs, values):
        self._typed_set("setInteger", Integer, vrs, values)

    def set_boolean(self, vrs, values):
        self._typed_set("setBoolean", Boolean, vrs, values)

    def set_string(self, vrs, values):
        self._typed_set("setString", String, vrs, values)

    # the FMI 3.0 names of the same calls (pythonfmu3; Float64 is LawSlave's get_real/set_real)
    get_int32, set_int32 = get_integer, set_integer
