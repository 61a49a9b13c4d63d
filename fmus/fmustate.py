"""The FMU state of the project's FMUs (fmi2GetFMUstate/SetFMUstate and their serialized
form): every variable plus the model's internal state. A mixin of :class:`fmus.slave.LawSlave`,
bundled with it into every FMU."""

from __future__ import annotations

import copy

from fmus.layout import state_from_bytes, state_to_bytes

_STATE_KEYS = {"v", "t", "ready", "clock", "model"}


class FmuState:
    """``_get_fmu_state``/``_set_fmu_state`` as pythonfmu calls them."""

    # pythonfmu keeps the returned object as the fmi2FMUstate and serializes it with the class's
    # _fmu_state_to_bytes/_fmu_state_from_bytes (JSON); bytes a host hands back may be anything,
    # so decoding never raises: an unreadable state becomes a marker that _set_fmu_state reports.
    def _get_fmu_state(self):
        try:
            return {"v": self.v, "t": self.t, "ready": self._ready,
                    "clock": (self._t_ref, self._h_ref, self._n, self._t_end),
                    "model": copy.deepcopy(self.model_state()) if self._ready else None}
        except BaseException as exc:
            self._fail("getFMUstate", self.t, exc)
            return {"invalid": f"{type(exc).__name__}: {exc}"}

    def _set_fmu_state(self, state):
        try:
            if not isinstance(state, dict) or "invalid" in state or set(state) != _STATE_KEYS:
                why = state.get("invalid") if isinstance(state, dict) else None
                raise ValueError(f"not an FMU state of this model ({why or 'unexpected content'})")
            if not isinstance(state["v"], dict) or set(state["v"]) != set(self._names):
                raise ValueError("FMU state of another model (its variables differ)")
            self.fv = [state["v"][n] for n in self._names]
            self.t = state["t"]
            self._t_ref, self._h_ref, self._n, self._t_end = state["clock"]
            self._ready = state["ready"]
            if state["model"] is not None:
                self.restore_model_state(copy.deepcopy(state["model"]))
            self._stale = [True] * len(self._parts)
            self._dirty_state = True
            self._failed = False
            self._held = bool(self._ready and state["v"].get("io.portable", False))
        except BaseException as exc:
            self._fail("setFMUstate", self.t, exc)

    _fmu_state_to_bytes = staticmethod(state_to_bytes)
    _fmu_state_from_bytes = staticmethod(state_from_bytes)

