"""The master with FMI 3.0 co-simulation FMUs it did not write: the Modelica Association's
Reference FMUs, built here from their sources, against fmpy.simulate_fmu and answers derived by
hand: every FMI 3.0 type, arrays connected whole, feedthrough with zero lag, event handling,
termination requests, and FMI 2.0 and 3.0 FMUs in one system."""

import json

import fmpy
import numpy as np
import pytest

from tests.generic.ssd import component, connection, results, ssd
from tests.generic.test_generic import ORDERINGS, first_order, run_system

SINGLE = {  # model: (start values, stop, step, fmpy's use_event_mode)
    "BouncingBall": ({"e": 0.6}, 3.0, 0.01, True),
    "Dahlquist": ({"k": 2.5}, 10.0, 0.1, False),
    "VanDerPol": ({"mu": 1.5}, 20.0, 0.01, False),
    "StateSpace": ({"B[1,1]": 2.0, "A[1,1]": -1.0, "A[2,2]": -2.0, "u[2]": 0.25}, 10.0, 0.1, False),
    # Stair asks to end in its event at 9 s; fmpy's event mode only leaves its event iteration
    # there and steps once more (to 9.2 s), so fmpy runs it without: the FMU ends within doStep
    "Stair": ({}, 10.0, 0.2, False),
    "Feedthrough": ({"Float64_continuous_input": 1.25, "Float32_continuous_input": 0.5, "Int8_input": -7,
                     "UInt16_input": 65000, "Int64_input": -(2 ** 40), "UInt32_input": 4000000000,
                     "Boolean_input": True, "Enumeration_input": 2, "String_input": "abc",
                     "Binary_input": "00ff10"}, 2.0, 0.1, False),
}


def fmpy_start(fmu, params) -> dict:
    """``params`` as fmpy takes them: array elements ``a[i,j]`` gathered into whole arrays
    (row-major), the other elements at their start values (read here from fmpy's model
    description, not the master's)."""
    md = fmpy.read_model_description(str(fmu))
    by_name = {v.name: v for v in md.modelVariables}
    out = {k: v for k, v in params.items() if "[" not in k}
    for key, value in params.items():
        if "[" not in key:
            continue
        name, ix = key[:-1].split("[")
        v = by_name[name]
        dims = [int(d.start if d.start is not None else by_name[d.variable.name].start) for d in v.dimensions]
        arr = out.setdefault(name, np.array([float(x) for x in v.start.split()]).reshape(dims))
        arr[tuple(int(i) - 1 for i in ix.split(","))] = value
    return {k: v.ravel().tolist() if isinstance(v, np.ndarray) else v for k, v in out.items()}


def fmpy_rows(model, fmu, params, stop, step, event_mode):
    """fmpy.simulate_fmu's result, one row per communication point (with event mode, fmpy also
    samples before each event: the row after it is the communication point's)."""
    ref = fmpy.simulate_fmu(str(fmu), start_values=fmpy_start(fmu, params), stop_time=stop, step_size=step,
                            output_interval=step, use_event_mode=event_mode)
    t = ref["time"]
    return ref[np.r_[np.diff(t) != 0, True]]


@pytest.mark.parametrize("model", sorted(SINGLE))
def test_single_reference_fmu_equals_fmpy_simulate_fmu(model, ref_fmus, tmp_path):
    params, stop, step, event_mode = SINGLE[model]
    status, out = run_system(tmp_path, "one", ssd("one", [component("m", model, params)], stop=stop, step=step),
                             {model: ref_fmus[model]})
    assert status == 0
    ours = results(out / "results.csv")
    ref = fmpy_rows(model, ref_fmus[model], params, stop, step, event_mode)
    assert len(ours["time"]) == len(ref)
    np.testing.assert_allclose(ours["time"], ref["time"], rtol=0, atol=1e-12)
    for name in ref.dtype.names[1:]:
        want = ref[name]
        if want.ndim == 2:  # an array: its elements, [1], [2], ...
            got = np.column_stack([ours[f"m.{name}[{i + 1}]"] for i in range(want.shape[1])])
        else:
            got = ours[f"m.{name}"]
        if want.dtype.kind == "f":
            # fmpy steps (k+1) h - k h, the master h: the last bit or two of a Real (test_generic)
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12, err_msg=name)
        else:
            assert np.array_equal(got, want.astype(float)), name
    if model == "Feedthrough":  # fmpy records no String or Binary: the values given, passed through
        assert set(ours["m.String_output"]) == {"abc"} and set(ours["m.Binary_output"]) == {"00ff10"}
        assert ours["m.UInt32_output"][-1] == 4000000000 and ours["m.Int64_output"][-1] == -(2 ** 40)
    if model == "Stair":  # it asks to end when its counter reaches 10: at 9 s, not at the stop time
        summary = json.loads((out / "summary.json").read_text())
        assert ours["time"][-1] == pytest.approx(9.0, abs=1e-12) and ours["m.counter"][-1] == 10
        assert summary["status"] == "ok" and summary["ended_by"]["component"] == "m"


def feedthrough_chain():
    """d (Dahlquist, x a state) -> f1 -> f2 (Feedthrough: output = input, same instant), Real
    through Float64 and the text types through f1 -> f2, declared in another order than the flow."""
    comps = [component("f2", "Feedthrough"), component("d", "Dahlquist", {"k": 0.5}),
             component("f1", "Feedthrough", {"String_input": "hello", "Binary_input": "c0ffee",
                                             "Int32_input": 123456, "Boolean_input": True})]
    conns = [connection(("f1", "Float64_continuous_output"), ("f2", "Float64_continuous_input")),
             connection(("d", "x"), ("f1", "Float64_continuous_input"))]
    conns += [connection(("f1", f"{k}_output"), ("f2", f"{k}_input")) for k in ("String", "Binary", "Int32", "Boolean")]
    return ssd("chain", comps, conns, stop=2.0, step=0.1)


@pytest.mark.parametrize("ordering", ORDERINGS)
def test_feedthrough_chain_of_fmi3_fmus_has_zero_lag(ordering, ref_fmus, tmp_path):
    fmus = {m: ref_fmus[m] for m in ("Feedthrough", "Dahlquist")}
    status, out = run_system(tmp_path, "chain", feedthrough_chain(), fmus, ordering)
    assert status == 0
    r = results(out / "results.csv")
    ref = fmpy_rows("Dahlquist", ref_fmus["Dahlquist"], {"k": 0.5}, 2.0, 0.1, False)
    np.testing.assert_allclose(r["d.x"], ref["x"], rtol=1e-12, atol=0)
    assert np.array_equal(r["f2.Float64_continuous_output"], r["d.x"])  # the same row: no lag through two
    assert set(r["f2.String_output"]) == {"hello"} and set(r["f2.Binary_output"]) == {"c0ffee"}
    assert set(r["f2.Int32_output"]) == {123456} and set(r["f2.Boolean_output"]) == {1.0}


def test_arrays_connect_whole_with_zero_lag(ref_fmus, tmp_path):
    """s1: x' = -x + u, y = x (u its start, (1, 2, 3); x from 0: this FMU sets its state to 0
    whatever x0 says); s2: y = u (D = I, feedthrough): s1.y -> s2.u as one connection of three
    elements; s2.y equals s1.y in the same row, s1.y fmpy's."""
    eye = {f"{m}[{i},{j}]": float(i == j) for m in ("C", "D") for i in (1, 2, 3) for j in (1, 2, 3)}
    p1 = {**{f"A[{i},{j}]": -float(i == j) for i in (1, 2, 3) for j in (1, 2, 3)},
          **{k: v for k, v in eye.items() if k[0] == "C"}, **{f"D[{i},{j}]": 0.0 for i in (1, 2, 3) for j in (1, 2, 3)}}
    p2 = {**{f"{m}[{i},{j}]": 0.0 for m in ("A", "B", "C") for i in (1, 2, 3) for j in (1, 2, 3)},
          **{k: v for k, v in eye.items() if k[0] == "D"}}
    comps = [component("s2", "StateSpace", p2), component("s1", "StateSpace", p1)]
    text = ssd("arrays", comps, [connection(("s1", "y"), ("s2", "u"))], stop=2.0, step=0.1)
    status, out = run_system(tmp_path, "arrays", text, {"StateSpace": ref_fmus["StateSpace"]})
    assert status == 0
    r = results(out / "results.csv")
    ref = fmpy_rows("StateSpace", ref_fmus["StateSpace"], p1, 2.0, 0.1, False)
    for i in (1, 2, 3):
        np.testing.assert_allclose(r[f"s1.y[{i}]"], ref["y"][:, i - 1], rtol=1e-12, atol=0)
        assert np.array_equal(r[f"s2.y[{i}]"], r[f"s1.y[{i}]"])
    assert r["s1.y[3]"][-1] == pytest.approx(3.0 * (1 - np.exp(-2.0)), rel=0.01)  # the ODE's answer, to its solver


def test_fmi2_and_fmi3_fmus_in_one_system(ref_fmus, c_fmus, tmp_path):
    """fo1 (FMI 2.0) -> f (FMI 3.0 Feedthrough, Float64) -> fo2 (FMI 2.0): the 3.0 FMU passes the
    2.0 output on at the same instant; fo1 and fo2 follow the hand-derived recurrences."""
    comps = [component("fo2", "FirstOrder", {"T": 0.25}), component("f", "Feedthrough"),
             component("fo1", "FirstOrder", {"T": 0.5, "u": 1.0})]
    conns = [connection(("fo1", "y"), ("f", "Float64_continuous_input")),
             connection(("f", "Float64_continuous_output"), ("fo2", "u"))]
    fmus = {"FirstOrder": c_fmus["FirstOrder"], "Feedthrough": ref_fmus["Feedthrough"]}
    status, out = run_system(tmp_path, "mixed", ssd("mixed", comps, conns, stop=2.0, step=0.01), fmus)
    assert status == 0
    r = results(out / "results.csv")
    t = r["time"]
    np.testing.assert_allclose(r["fo1.y"], 1.0 - np.exp(-t / 0.5), rtol=0, atol=1e-12)
    assert np.array_equal(r["f.Float64_continuous_output"], r["fo1.y"])
    np.testing.assert_allclose(r["fo2.y"], first_order(r["fo1.y"][:-1], 0.0, 0.25, 0.01), rtol=0, atol=1e-13)


def test_a_termination_request_of_an_fmi3_fmu_ends_a_system(ref_fmus, tmp_path, capsys):
    comps = [component("ball", "BouncingBall"), component("stair", "Stair")]
    status, out = run_system(tmp_path, "ends", ssd("ends", comps, stop=10.0, step=0.01),
                             {m: ref_fmus[m] for m in ("BouncingBall", "Stair")})
    assert status == 0
    r = results(out / "results.csv")
    summary = json.loads((out / "summary.json").read_text())
    assert r["time"][-1] == pytest.approx(9.0, abs=1e-9) and summary["ended_by"]["component"] == "stair"


def test_type_mismatch_and_array_size_are_one_line_exit_2(ref_fmus, tmp_path, capsys):
    comps = [component("a", "Feedthrough"), component("b", "Feedthrough")]
    bad = ssd("bad", comps, [connection(("a", "Binary_output"), ("b", "String_input"))], stop=1.0, step=0.1)
    status, _ = run_system(tmp_path, "bad", bad, {"Feedthrough": ref_fmus["Feedthrough"]})
    err = capsys.readouterr().err
    assert status == 2 and "type mismatch, Binary output to String input" in err and "Traceback" not in err
