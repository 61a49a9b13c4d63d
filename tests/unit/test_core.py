"""The generic core with plain-Python components (no FMU build): orderings, feedthrough
stages, algebraic loops, errors, divergence, observers. Runs in well under a second."""

import math

import numpy as np
import pytest

from cosim_core.component import Component, VarInfo
from cosim_core.errors import AlgebraicLoopError, ComponentError, DivergenceError, SystemDescriptionError
from cosim_core.master import Master
from cosim_core.observers import Observer
from cosim_core.system import System


def var(name, causality, depends=None):
    return VarInfo(name, "Real", causality, "continuous", "", "", 0, depends)


class Source(Component):
    """y = k (the step number since setup), no inputs."""

    def __init__(self, name):
        self.name, self.variables = name, {"y": var("y", "output", ())}

    def setup(self, start_time, stop_time, parameters, inputs, outputs):
        self.k = 0

    def set_inputs(self, values, which=None):
        pass

    def step(self, t, h):
        self.k += 1

    def get_outputs(self):
        return [float(self.k)]

    def get_extra(self, names):
        return []

    def terminate(self):
        pass


class Gain(Component):
    """y = g * u (direct feedthrough), or, with ``state``, y = x and x <- g * u at each step."""

    def __init__(self, name, g=2.0, state=False, fail_at=None):
        self.name, self.g, self.state, self.fail_at = name, g, state, fail_at
        self.variables = {"u": var("u", "input"), "y": var("y", "output", () if state else ("u",))}

    def setup(self, start_time, stop_time, parameters, inputs, outputs):
        self.u, self.x = 0.0, 0.0

    def set_inputs(self, values, which=None):
        self.u = values[0]

    def step(self, t, h):
        if self.fail_at is not None and t >= self.fail_at:
            raise ComponentError(self.name, t, "failed on purpose")
        self.x = self.g * self.u

    def get_outputs(self):
        return [self.x if self.state else self.g * self.u]

    def get_extra(self, names):
        return []

    def terminate(self):
        pass


def chain(*comps):
    s = System("chain", {}, [])
    for c in comps:
        s.add(c.name, "python")
    for a, b in zip(comps, comps[1:]):
        s.connect((a.name, "y"), (b.name, "u"))
    return s, {c.name: c for c in comps}


def run(system, comps, ordering="jacobi", stop=0.05, **kw):
    m = Master(system, comps, step_size=0.01, stop=stop, ordering=ordering, record="all", **kw)
    m.setup()
    res = m.run()
    m.terminate()
    return res


def test_jacobi_resolves_a_feedthrough_chain_with_zero_lag():
    res = run(*chain(Source("src"), Gain("a"), Gain("b", 3.0)))
    np.testing.assert_array_equal(res.column("b.y"), 6.0 * res.column("src.y"))  # no step of lag


def test_states_lag_one_step_in_jacobi_and_none_in_gauss_seidel():
    jac = run(*chain(Source("src"), Gain("a", state=True)))
    np.testing.assert_array_equal(jac.column("a.y")[1:], 2.0 * jac.column("src.y")[:-1])  # held inputs
    gs = run(*chain(Source("src"), Gain("a", state=True)), ordering="gauss-seidel")
    np.testing.assert_array_equal(gs.column("a.y")[1:], 2.0 * gs.column("src.y")[1:])  # source stepped first


def test_algebraic_loop_is_named():
    a, b = Gain("a"), Gain("b")
    s, comps = chain(a, b)
    s.connect(("b", "y"), ("a", "u"))
    with pytest.raises(AlgebraicLoopError, match="a.*b|b.*a"):
        Master(s, comps, step_size=0.01, stop=0.1)


def test_bad_connection_names_component_and_variable():
    s, comps = chain(Source("src"), Gain("a"))
    s.connect(("src", "nope"), ("a", "u"))
    with pytest.raises(SystemDescriptionError, match="nope"):
        Master(s, comps, step_size=0.01, stop=0.1)


def test_failure_keeps_the_rows_and_names_the_component():
    res = run(*chain(Source("src"), Gain("a", fail_at=0.03)), stop=1.0)
    assert isinstance(res.error, ComponentError) and "'a'" in str(res.error)
    assert res.time[-1] == pytest.approx(0.03) and len(res.time) == 4


class Blows(Gain):
    def get_outputs(self):
        return [math.inf if self.u >= 3 else self.u]


def test_divergence_stops_the_run_at_the_first_non_finite_value():
    res = run(*chain(Source("src"), Blows("x")), stop=1.0)
    assert isinstance(res.error, DivergenceError) and "x.y is not finite" in str(res.error)
    # kept: the rows up to and with the first non-finite value (at t = 0.03 s, where u = 3)
    assert res.time[-1] == pytest.approx(0.03) and math.isinf(res.column("x.y")[-1])
    assert np.isfinite(res.data[:-1]).all()


def test_observers_see_every_communication_point_and_can_stop_the_run():
    class Count(Observer):
        def __init__(self):
            self.points, self.steps = [], 0

        def communication_point(self, k, t, outs):
            self.points.append(k)
            if k == 3:
                raise ComponentError("observer", t, "enough")

        def stepped(self, k, t):
            self.steps += 1

        def finished(self, error):
            return {"count": {"points": len(self.points), "error": str(error)}}

    s, comps = chain(Source("src"), Gain("a"))
    m = Master(s, comps, step_size=0.01, stop=1.0, record="all")
    m.setup()
    obs = Count()
    res = m.run(observers=[obs])
    assert obs.points == [0, 1, 2, 3] and obs.steps == 3
    assert res.stats["count"]["points"] == 4 and "enough" in res.stats["count"]["error"]


def test_slave_slots_are_checked_when_the_class_is_laid_out():
    """A slot names consecutive variables (it becomes a slice of the value list); parts cover
    each feedthrough output once; a slot that breaks either rule is a TypeError at once."""
    from fmus.slave import In, LawSlave, Out

    class Gap(LawSlave):
        VARS = [In("a"), In("b"), In("c")]
        SLOTS = {"ac": ("a", "c")}

    with pytest.raises(TypeError, match="not consecutive"):
        Gap._layout()

    class Uncovered(LawSlave):
        SPLIT = True
        VARS = [In("u"), Out("y", depends=("u",)), Out("z", depends=("u",))]
        PARTS = {"y": ("compute_y", ("u",), ("y",))}

    with pytest.raises(TypeError, match="cover each feedthrough output once"):
        Uncovered._layout()

    class Fine(LawSlave):
        VARS = [In("a"), In("b"), Out("y", depends=("a",))]
        SLOTS = {"ab": ("a", "b"), "y": "y"}

    lay = Fine._layout()
    assert (lay["slots"].ab, lay["slots"].y) == (slice(0, 2), 2)


def test_the_failure_line_reads_back_what_was_written():
    from cosim_core.failure import failure_line, parse_failure

    cases = [(ValueError("segment '1:2%d' is not 't_start:t_end:w'"), "segment '1:2%d' is not 't_start:t_end:w'"),
             (KeyboardInterrupt(), ""), (RuntimeError("first\nsecond"), "first")]
    for (exc, message), call in zip(cases, ("exitInitializationMode", "output evaluation", "doStep")):
        line = failure_line("ReferenceCart", "cart 1", call, 0.125, exc)
        got = parse_failure(f"{line}\nTraceback (most recent call last):\n  ...")
        assert got == {"model": "ReferenceCart", "instance": "cart 1", "call": call,
                       "t": "0.125", "error": type(exc).__name__, "message": message}, got
    assert parse_failure("an FMU of another tool said: failed in doStep") is None and parse_failure("") is None


def test_a_component_answering_with_more_outputs_than_it_has_stops_the_run():
    """The value buffer keeps its length: an answer with one value too many is the run's error,
    not values shifted into the next component's columns."""
    class Chatty(Source):
        def get_outputs(self):
            return [float(self.k)] * (2 if self.k >= 3 else 1)

    res = run(*chain(Chatty("src"), Gain("g", state=True)), stop=1.0)
    assert isinstance(res.error, ComponentError) and "+1 output values" in str(res.error)
    assert res.steps == 2 and len(res.time) == 3  # the rows before it, values unshifted
    assert list(res.column("src.y")) == [0.0, 1.0, 2.0]
