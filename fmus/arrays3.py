"""FMI 3.0 arrays of the project's FMUs: a run of variables ``prefix[1]`` .. ``prefix[n]`` of the
table (:func:`fmus.layout.array`, the thesis's vectors: x_hat, the residuals, z, ...) is one FMI
3.0 Float64 array ``prefix`` of n elements. A master that reads FMI 3.0 arrays as their
elements (``prefix[i]``, this project's) sees the names of the FMI 2.0 FMUs. Bundled with the
adapter into every FMU; used by its FMI 3.0 flavour only."""

from __future__ import annotations

import re

ELEMENT = re.compile(r"^(.*)\[(\d+)\]$")


def groups(VARS) -> list:  # noqa: N803 (the class attribute)
    """(array name, or None for a scalar; its VARS positions), in VARS order."""
    out, i = [], 0
    while i < len(VARS):
        m = ELEMENT.match(VARS[i].name)
        j = i
        if m and m[2] == "1" and VARS[i].type == "Real":
            while j < len(VARS) and VARS[j].name == f"{m[1]}[{j - i + 1}]" and VARS[j].type == "Real" \
                    and VARS[j].causality == VARS[i].causality:
                j += 1
        if j - i > 1:
            out.append((m[1], list(range(i, j))))
            i = j
        else:
            out.append((None, [i]))
            i += 1
    return out


def common_description(texts) -> str:
    """What the elements' descriptions share (each ends with its element's own name)."""
    words = [t.split() for t in texts]
    shared = []
    for column in zip(*words):
        if len(set(column)) != 1:
            break
        shared.append(column[0])
    return " ".join(shared)


class Fmi3Arrays:
    """A mixin of :class:`fmus.slave.LawSlave`: the FMI 3.0 registration (arrays, and FMI 3.0's
    independent variable ``time`` last), and the table's positions of the value references of
    a Float64 call, each a scalar or a whole array (LawSlave plans a call once per list)."""

    def _register3(self, Real, Causality, Variability, Dimension) -> None:  # noqa: N803 (pythonfmu3's classes)
        self._fmi3_pos = {}
        for name, pos in groups(self.VARS):
            if name is None:
                self._register(self.VARS[pos[0]], pos[0])
            else:
                self._register_array(name, pos, Real, Dimension)
            self._fmi3_pos[len(self.vars) - 1] = tuple(pos)
        self.register_variable(Real("time", causality=Causality.independent, variability=Variability.continuous,
                                    description="simulation time", getter=lambda: self.t), nested=False)
        self._fmi3_pos[len(self.vars) - 1] = (len(self.VARS),)  # get_real reads self.t there

    def _register_array(self, name, pos, Real, Dimension) -> None:  # noqa: N803
        first = self.VARS[pos[0]]
        kw = self._variable_kw(first, pos[0])
        kw.pop("getter", None)
        kw.pop("setter", None)
        kw["description"] = common_description([self.VARS[i].description for i in pos]) or None
        if first.causality in ("parameter", "input"):
            setters = [self._setter(i, "Real") for i in pos]

            def set_all(values, _s=setters):
                for s, x in zip(_s, values):
                    s(x)
            kw["setter"] = set_all
        state_only = first.causality == "output" and first.depends is None

        def get_all(_pos=tuple(pos)):
            if first.causality == "output":
                self._fresh(state_only)
            return [self.fv[i] for i in _pos]
        kw["getter"] = get_all
        self.register_variable(Real(name, start=[self.fv[i] for i in pos], dimensions=[Dimension(start=str(len(pos)))],
                                    **kw), nested=False)

    def _positions(self, vrs) -> list:
        """The table's positions of FMI 3.0 references (a KeyError for one the FMU has not)."""
        where = self._fmi3_pos
        return [p for vr in vrs for p in where[vr]]
