"""The master with FMUs this project did not write (FMI 2.0 co-simulation FMUs in C, compiled
here) and SSP files written by hand: every variable type, feedthrough chains, termination
requests, the SSP features it reads, against fmpy.simulate_fmu and hand-derived answers."""

import json
import math
from pathlib import Path
from xml.etree import ElementTree as ET

import fmpy
import numpy as np
import pytest

from orchestrator.cli import main
from tests.generic.ssd import component, connection, package, parameter_set, results, ssd, with_resource

ORDERINGS = ("jacobi", "gauss-seidel")

SINGLE = {  # model: (start values, stop, step)
    "FirstOrder": ({"x0": 0.3, "T": 0.4, "k": 2.0, "u": 1.5}, 2.0, 0.01),
    "Gain": ({"k": -1.5, "b": 0.25, "u": 0.7}, 1.0, 0.01),
    "Counter": ({"period": 2, "label": "abc", "inc": 3, "enable": True}, 1.0, 0.1),
    "Stopper": ({"stop_at": 1.005, "u": 2.0}, 5.0, 0.01),
}


def run_system(tmp_path, name, ssd_text, fmus, ordering="jacobi", files=None, run_extra=""):
    """Write <name>.ssp and a scenario that names it; `formation run`; (exit status, folder)."""
    package(tmp_path / f"{name}.ssp", ssd_text, fmus, files)
    scenario = tmp_path / f"{name}.toml"
    scenario.write_text(f'system = "{name}.ssp"\n[run]\nordering = "{ordering}"\n{run_extra}')
    status = main(["run", str(scenario), "--out", str(tmp_path / "out")])
    return status, tmp_path / "out" / name


@pytest.mark.parametrize("ordering", ORDERINGS)
@pytest.mark.parametrize("model", sorted(SINGLE))
def test_single_fmu_equals_fmpy_simulate_fmu(model, ordering, c_fmus, tmp_path):
    params, stop, step = SINGLE[model]
    text = ssd("one", [component("m", model, params)], stop=stop, step=step)
    status, out = run_system(tmp_path, "one", text, {model: c_fmus[model]}, ordering)
    assert status == 0
    ours = results(out / "results.csv")
    ref = fmpy.simulate_fmu(str(c_fmus[model]), start_values=params, stop_time=stop, step_size=step,
                            output_interval=step)
    assert len(ours["time"]) == len(ref)
    np.testing.assert_allclose(ours["time"], ref["time"], rtol=0, atol=1e-12)
    # Integer and Boolean values exactly; Real values within 1e-12: fmpy passes each step the
    # difference of two grid times ((k+1) h - k h, h to the last bit or two), the master the
    # step size h itself (the formation's bit-for-bit equality with the direct laws needs it)
    for name in ref.dtype.names[1:]:
        want = ref[name].astype(float)
        if ref.dtype[name].kind == "f":
            np.testing.assert_allclose(ours[f"m.{name}"], want, rtol=0, atol=1e-12, err_msg=name)
        else:
            assert np.array_equal(ours[f"m.{name}"], want), name
    if model == "Counter":  # fmpy does not record String outputs; the hand-derived text
        assert ours["m.text"] == [f"abc:{int(c)}" for c in ref["count"]]
    if model == "Stopper":  # the FMU's own end: the last sample at its last successful time
        assert ours["time"][-1] == pytest.approx(1.005, abs=1e-12) and ours["m.steps"][-1] == 101
        summary = json.loads((out / "summary.json").read_text())
        assert summary["status"] == "ok" and summary["ended_by"]["component"] == "m"


def chain(c_fmus):
    """fo1 -> g -> fo2, declared in the order [g, fo2, fo1] (the signal flow is not the file's)."""
    comps = [component("g", "Gain", {"k": 2.0, "b": 0.1}), component("fo2", "FirstOrder", {"T": 0.25}),
             component("fo1", "FirstOrder", {"T": 0.5, "u": 1.0})]
    conns = [connection(("g", "y"), ("fo2", "u")), connection(("fo1", "y"), ("g", "u"))]
    return ssd("chain", comps, conns, stop=2.0, step=0.01), {"Gain": c_fmus["Gain"], "FirstOrder": c_fmus["FirstOrder"]}


def first_order(u, x0, T, h):
    """The FMU's own recurrence x+ = u + (x - u) e^(-h/T), u per step (hand-derived)."""
    a, x = math.exp(-h / T), [x0]
    for uk in u:
        x.append(uk + (x[-1] - uk) * a)
    return np.array(x)


def test_feedthrough_chain_zero_lag_in_both_orderings(c_fmus, tmp_path):
    runs = {}
    for ordering in ORDERINGS:
        (tmp_path / ordering).mkdir()
        status, out = run_system(tmp_path / ordering, "chain", *chain(c_fmus), ordering=ordering)
        assert status == 0
        r = runs[ordering] = results(out / "results.csv")
        t = r["time"]
        np.testing.assert_allclose(r["fo1.y"], 1.0 - np.exp(-t / 0.5), rtol=0, atol=1e-12)  # analytic
        assert np.array_equal(r["g.y"], 2.0 * r["fo1.y"] + 0.1)  # the same instant: no lag
        # fo2 integrates g held over each step: g(t_k) in Jacobi; in Gauss-Seidel fo1 and g step
        # first (signal flow), so fo2 holds g(t_k+1)
        u = r["g.y"][:-1] if ordering == "jacobi" else r["g.y"][1:]
        np.testing.assert_allclose(r["fo2.y"], first_order(u, 0.0, 0.25, 0.01), rtol=0, atol=1e-13)
    assert np.abs(runs["jacobi"]["fo2.y"] - runs["gauss-seidel"]["fo2.y"]).max() > 1e-3


def counters(n, gauss_seidel):
    """c1 counts 1 per step; c2 adds c1's count when c1 ticks (count even), hand-derived."""
    c1, c2, rows = 0, 0, [(0, 0)]
    for _ in range(n):
        seen = c1 + 1 if gauss_seidel else c1
        if seen % 2 == 0:
            c2 += seen
        c1 += 1
        rows.append((c1, c2))
    return np.array(rows, dtype=float)


@pytest.mark.parametrize("ordering", ORDERINGS)
def test_integer_boolean_string_signals(ordering, c_fmus, tmp_path):
    comps = [component("c2", "Counter", {"label": "two"}), component("c1", "Counter", {"period": 2})]
    conns = [connection(("c1", "count"), ("c2", "inc")), connection(("c1", "tick"), ("c2", "enable"))]
    status, out = run_system(tmp_path, "counters", ssd("counters", comps, conns, stop=1.0, step=0.1),
                             {"Counter": c_fmus["Counter"]}, ordering)
    assert status == 0
    r = results(out / "results.csv")
    want = counters(10, ordering == "gauss-seidel")
    assert np.array_equal(r["c1.count"], want[:, 0]) and np.array_equal(r["c2.count"], want[:, 1])
    assert np.array_equal(r["c2.tick"], (want[:, 1] % 3 == 0).astype(float))
    assert r["c2.text"] == [f"two:{int(c)}" for c in want[:, 1]] and r["c1.text"][3] == "counter:3"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outputs"]["c2.count"] == {"type": "Integer", "unit": None, "final": int(want[-1, 1]),
                                              "min": 0, "max": int(want[-1, 1])}
    assert summary["outputs"]["c2.text"]["final"] == f"two:{int(want[-1, 1])}"


def test_termination_request_in_partitions_stops_with_one_error_not_mixed_rows(c_fmus, tmp_path, capsys):
    """The other worker does not know of the request (its next rows would be of another time):
    the run stops with one error naming the case, the rows up to the request kept, no hang."""
    comps = [component("st", "Stopper", {"stop_at": 0.505}), component("fo", "FirstOrder", {"T": 0.5, "u": 1.0})]
    text = ssd("ends2", comps, [connection(("fo", "y"), ("st", "u"))], stop=5.0, step=0.01)
    status, out = run_system(tmp_path, "ends2", text, {"Stopper": c_fmus["Stopper"],
                             "FirstOrder": c_fmus["FirstOrder"]}, run_extra="processes = 2\n")
    cap = capsys.readouterr()
    err = cap.out + cap.err  # the run's line (stdout) and nothing else
    assert status != 0 and "not supported in partitions" in err and "Traceback" not in err
    r = results(out / "results.csv")
    assert r["time"][-1] == pytest.approx(0.5, abs=1e-12) and len(r["time"]) == 51


@pytest.mark.parametrize("ordering", ORDERINGS)
def test_termination_request_ends_the_run_ok_with_its_last_sample(ordering, c_fmus, tmp_path, capsys):
    comps = [component("st", "Stopper", {"stop_at": 0.505}), component("fo", "FirstOrder", {"T": 0.5, "u": 1.0})]
    text = ssd("ends", comps, [connection(("fo", "y"), ("st", "u"))], stop=5.0, step=0.01)
    status, out = run_system(tmp_path, "ends", text, {"Stopper": c_fmus["Stopper"], "FirstOrder": c_fmus["FirstOrder"]},
                             ordering)
    assert status == 0
    assert "ended at t=0.505 s at the request of 'st'" in capsys.readouterr().out
    r = results(out / "results.csv")
    assert len(r["time"]) == 52 and r["time"][-1] == pytest.approx(0.505, abs=1e-12)
    assert r["st.y"][-1] == pytest.approx(0.505, abs=1e-12) and r["st.steps"][-1] == 51
    # the integral of u = fo.y, held per step (Jacobi: fo.y(t_k); Gauss-Seidel: fo steps first,
    # fo.y(t_k+1)), the last step cut at 0.505
    fo = r["fo.y"][:51]
    held = fo[:-1] if ordering == "jacobi" else fo[1:]
    last = fo[50] if ordering == "jacobi" else r["fo.y"][51]
    assert r["st.integral"][-1] == pytest.approx(0.01 * held.sum() + 0.005 * last, abs=1e-12)
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["status"] == "ok" and meta["stats"]["ended_by"] == {"component": "st", "time": pytest.approx(0.505)}


def test_ssp_parameter_sources_mappings_units_and_transformations(c_fmus, tmp_path):
    fo_with_defaults = with_resource(c_fmus["FirstOrder"], tmp_path / "FirstOrderD.fmu", "defaults.ssv",
                                     parameter_set({"k": 3.0, "T": 9.0}))
    mapping = ('<ssd:ParameterMapping><ssm:ParameterMapping version="1.0"><ssm:MappingEntry source="tau" '
               'target="T"><ssc:LinearTransformation factor="0.5"/></ssm:MappingEntry></ssm:ParameterMapping>'
               '</ssd:ParameterMapping>')
    fo1_bindings = ('<ssd:ParameterBindings>'
                    '<ssd:ParameterBinding source="defaults.ssv" sourceBase="component"/>'  # k = 3, T = 9
                    f'<ssd:ParameterBinding><ssd:ParameterValues>{parameter_set({"tau": 1.0, "u": 1.0})}'
                    f'</ssd:ParameterValues>{mapping}</ssd:ParameterBinding>'  # T = 0.5 (later wins)
                    '</ssd:ParameterBindings>')
    km = '<ssd:Connectors><ssd:Connector name="y" kind="output"><ssc:Real unit="km"/></ssd:Connector></ssd:Connectors>'
    comps = [f'<ssd:Component name="fo1" source="resources/FirstOrderD.fmu">{km}{fo1_bindings}</ssd:Component>',
             '<ssd:Component name="fo2" source="resources/FirstOrder.fmu"><ssd:Connectors><ssd:Connector name="u" '
             'kind="input"><ssc:Real unit="m"/></ssd:Connector></ssd:Connectors></ssd:Component>',
             component("g", "Gain", {"k": 1.0}),
             component("c1", "Counter", {"period": 2}), component("c2", "Counter")]
    conns = [connection(("fo1", "y"), ("fo2", "u")),  # km -> m: x 1000
             connection(("fo1", "y"), ("g", "u"), '<ssc:LinearTransformation factor="2.0" offset="0.1"/>',
                        ' suppressUnitConversion="true"'),
             connection(("c1", "tick"), ("c2", "enable"), '<ssc:BooleanMappingTransformation>'
                        '<ssc:MapEntry source="true" target="false"/><ssc:MapEntry source="false" target="true"/>'
                        '</ssc:BooleanMappingTransformation>')]
    units = ('<ssd:Units><ssc:Unit name="km"><ssc:BaseUnit m="1" factor="1000"/></ssc:Unit>'
             '<ssc:Unit name="m"><ssc:BaseUnit m="1"/></ssc:Unit></ssd:Units>')
    system_bindings = ('<ssd:ParameterBindings><ssd:ParameterBinding source="resources/fo2.ssv" prefix="fo2."/>'
                       '</ssd:ParameterBindings>')  # fo2.T = 0.2 from a file, named by the prefix
    text = ssd("features", comps, conns, stop=1.0, step=0.01, system_extra=system_bindings, root_extra=units)
    fmus = {"FirstOrderD": fo_with_defaults, "FirstOrder": c_fmus["FirstOrder"], "Gain": c_fmus["Gain"],
            "Counter": c_fmus["Counter"]}
    status, out = run_system(tmp_path, "features", text, fmus, files={"resources/fo2.ssv": parameter_set({"T": 0.2})})
    assert status == 0
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["parameters"]["fo1"] == {"k": 3.0, "T": 0.5, "u": 1.0} and meta["parameters"]["fo2"] == {"T": 0.2}
    assert meta["step"] == 0.01 and meta["stop"] == 1.0  # the DefaultExperiment
    r = results(out / "results.csv")
    t = r["time"]
    np.testing.assert_allclose(r["fo1.y"], 3.0 * (1.0 - np.exp(-t / 0.5)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(r["g.y"], 2.0 * r["fo1.y"] + 0.1, rtol=0, atol=1e-15)
    np.testing.assert_allclose(r["fo2.y"], first_order(1000.0 * r["fo1.y"][:-1], 0.0, 0.2, 0.01), rtol=1e-13,
                               atol=1e-10)
    # c2 counts when c1 does NOT tick (inverted by the mapping): c1's count odd at t_k
    want = np.concatenate([[0], np.cumsum([1 if k % 2 else 0 for k in range(100)])])
    assert np.array_equal(r["c2.count"], want)


def one_line_exit_2(capsys, argv, needle):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


REFUSED = {
    "nested": (ssd("n", [component("fo", "FirstOrder"), '<ssd:System name="inner"/>']), "nested ssd:System 'inner'"),
    "connector type": (ssd("n", ['<ssd:Component name="fo" source="resources/FirstOrder.fmu"><ssd:Connectors>'
                                 '<ssd:Connector name="y" kind="output"><ssc:Integer/></ssd:Connector>'
                                 '</ssd:Connectors></ssd:Component>']),
                       "connector 'y': declared Integer but the FMU's variable is Real"),
    "connection type": (ssd("n", [component("fo", "FirstOrder"), component("c", "Counter")],
                            [connection(("fo", "y"), ("c", "inc"))]), "type mismatch, Real output to Integer input"),
    "model exchange": (ssd("n", ['<ssd:Component name="fo" source="resources/FirstOrder.fmu" '
                                 'implementation="ModelExchange"/>']), "only co-simulation FMUs"),
    "system connector": (ssd("n", [component("fo", "FirstOrder")],
                             ['<ssd:Connection startConnector="x" endElement="fo" endConnector="u"/>']),
                         "from a connector of the system itself"),
    "names annotation": (ssd("n", [component("a_fo", "FirstOrder"), component("b_fo", "FirstOrder")],
                             system_extra='<ssd:Annotations><ssc:Annotation type="org.formation-cosim.names"><names>'
                                          '<component ssp="a_fo" name="x.fo"/><component ssp="b_fo" name="x.fo"/>'
                                          '</names></ssc:Annotation></ssd:Annotations>'),
                         "annotation org.formation-cosim.names: entry ssp='b_fo' name='x.fo' is missing a name or "
                         "repeats one"),
    "unknown element": (ssd("n", [component("fo", "FirstOrder")], [connection(("fo", "y"), ("nobody", "u"))]),
                        "no component named 'nobody'"),
    "parameter type": (ssd("n", [component("c", "Counter", {"period": 1.5})]),
                       "parameter 'period' of component 'c' is Integer, the value is Real"),
    "ssp 2.0": (ssd("n", [component("fo", "FirstOrder")]).replace("/SSP1/", "/SSP2/"),
                "an SSP 2.0 system: this master reads SSP 1.0 (its FMUs may be FMI 2.0 or 3.0); SSP 2.0 is not read"),
    "bad unit": (ssd("n", ['<ssd:Component name="fo" source="resources/FirstOrder.fmu"><ssd:Connectors>'
                           '<ssd:Connector name="y" kind="output"><ssc:Real unit="s"/></ssd:Connector>'
                           '</ssd:Connectors></ssd:Component>', component("g", "Gain")],
                     [connection(("fo", "y"), ("g", "u"))],
                     root_extra='<ssd:Units><ssc:Unit name="s"><ssc:BaseUnit s="1"/></ssc:Unit></ssd:Units>'),
                 None),
}


@pytest.mark.parametrize("case", sorted(REFUSED))
def test_unsupported_or_inconsistent_ssp_is_one_line_exit_2(case, c_fmus, tmp_path, capsys):
    text, needle = REFUSED[case]
    ssp = package(tmp_path / "x.ssp", text, {m: c_fmus[m] for m in ("FirstOrder", "Counter", "Gain")})
    if needle is None:  # a unit the other end does not declare: nothing to convert, it runs
        assert main(["validate", str(ssp)]) == 0
        return
    one_line_exit_2(capsys, ["validate", str(ssp)], needle)
    one_line_exit_2(capsys, ["run", str(ssp), "--out", str(tmp_path / "out")], needle)
    assert not (tmp_path / "out").exists()


def test_a_failing_system_keeps_its_results_and_the_next_one_runs(c_fmus, tmp_path, capsys):
    bad = package(tmp_path / "bad.ssp", ssd("bad", [component("fo", "FirstOrder", {"T": -1.0})], stop=1.0),
                  {"FirstOrder": c_fmus["FirstOrder"]})
    good = package(tmp_path / "good.ssp", *chain(c_fmus))
    assert main(["run", str(bad), str(good), "--out", str(tmp_path / "out")]) == 1
    out = capsys.readouterr().out
    assert "bad: FAILED: component 'fo' failed at t=0 s: doStep: time constant T must be > 0, got -1" in out, out
    assert "good: ok" in out
    assert results(tmp_path / "out" / "bad" / "results.csv")["time"].tolist() == [0.0]
    report = (tmp_path / "out" / "report.md").read_text()
    assert "## bad" in report and "## good" in report and "| g.y |" in report
    assert (tmp_path / "out" / "good" / "figures" / "fo2.png").is_file()


def test_fmu_container_of_c_fmus_equals_fmpy(c_fmus, tmp_path):
    from orchestrator.run.thirdparty import build_container

    box = build_container({"FirstOrder.fmu": c_fmus["FirstOrder"], "Gain.fmu": c_fmus["Gain"]},
                          [(("FirstOrder.fmu", "y"), ("Gain.fmu", "u"))],
                          [("FirstOrder.fmu", "y"), ("Gain.fmu", "y")],
                          {("FirstOrder.fmu", "T"): 0.5, ("FirstOrder.fmu", "u"): 1.0}, tmp_path / "Box.fmu", 0.01)
    status, out = run_system(tmp_path, "box", ssd("box", [component("box", "Box")], stop=1.0, step=0.01),
                             {"Box": box})
    assert status == 0
    ours = results(out / "results.csv")
    ref = fmpy.simulate_fmu(str(box), stop_time=1.0, step_size=0.01, output_interval=0.01)
    assert len(ref) == len(ours["time"]) == 101
    for name in ref.dtype.names[1:]:  # the step sizes differ in the last bits (see above)
        np.testing.assert_allclose(ours[f"box.{name}"], ref[name], rtol=0, atol=1e-12, err_msg=name)
    t = ours["time"]  # inside the box: the first-order answer, and the gain of it
    np.testing.assert_allclose(ours["box.FirstOrder_y"], 1.0 - np.exp(-t / 0.5), rtol=0, atol=1e-12)
    assert np.abs(ours["box.Gain_y"] - 2.0 * ours["box.FirstOrder_y"]).max() < 2.0 * 0.01 / 0.5


def test_exported_ssp_is_schema_valid_and_reads_back(c_fmus, tmp_path, fmu_dir, capsys):
    from lxml import etree

    xsd = etree.XMLSchema(etree.parse(str(Path(fmpy.__file__).parent / "ssp" / "schema" /
                                          "SystemStructureDescription.xsd")))
    import zipfile

    from cosim_core.ssp import read_ssp, write_ssp

    assert main(["export", "paper2_covert1", "--out", str(tmp_path / "f.ssp"), "--fmus", str(fmu_dir)]) == 0
    docs = [zipfile.ZipFile(tmp_path / "f.ssp").read("SystemStructure.ssd")]
    # a system without connections, and one with transformations, read from hand-written files
    for name, text in (("lone", ssd("lone", [component("fo", "FirstOrder")], stop=1.0)),
                       ("features", ssd("x", [component("c1", "Counter"), component("c2", "Counter"),
                                              component("fo", "FirstOrder"), component("g", "Gain")],
                                        [connection(("c1", "tick"), ("c2", "enable"),
                                                    '<ssc:BooleanMappingTransformation><ssc:MapEntry source="true" '
                                                    'target="false"/></ssc:BooleanMappingTransformation>'),
                                         connection(("fo", "y"), ("g", "u"),
                                                    '<ssc:LinearTransformation factor="2" offset="1"/>')]))):
        system, _ = read_ssp(package(tmp_path / f"{name}_in.ssp", text, {m: c_fmus[m] for m in
                                                                           ("FirstOrder", "Counter", "Gain")}))
        path = write_ssp(system, tmp_path / f"{name}.ssp", {"stop": 1.0, "step": 0.01})
        docs.append(zipfile.ZipFile(path).read("SystemStructure.ssd"))
        back, _ = read_ssp(path)
        assert back.connections == system.connections and [c.transform for c in back.connections] == \
            [c.transform for c in system.connections]
    for doc in docs:
        assert xsd.validate(etree.fromstring(doc)), xsd.error_log
    assert b"<ssd:Connections" not in docs[1]
    one_line_exit_2(capsys, ["export", "paper2_covert1", "--out", str(tmp_path / "x.xml"), "--fmus", str(fmu_dir)],
                    "not .xml")


def test_exported_component_names_have_no_dots_and_read_back_as_the_projects(c_fmus, tmp_path, fmu_dir):
    import zipfile

    from cosim_core.errors import SystemDescriptionError
    from cosim_core.ssp import read_ssp, write_ssp
    from cosim_core.ssp_names import SSD
    from cosim_core.system import ComponentSpec, System

    assert main(["export", "paper2_covert1", "--out", str(tmp_path / "c.ssp"), "--fmus", str(fmu_dir)]) == 0
    root = ET.fromstring(zipfile.ZipFile(tmp_path / "c.ssp").read("SystemStructure.ssd"))
    names = [c.get("name") for c in root.iter(f"{{{SSD}}}Component")]
    ends = [c.get(k) for c in root.iter(f"{{{SSD}}}Connection")
            for k in ("startElement", "endElement")]
    assert "leader_plant" in names and "f1_ctrl" in names and not any("." in n for n in names + ends)
    system, _ = read_ssp(tmp_path / "c.ssp")
    assert "leader.plant" in system.components and "leader_plant" not in system.components
    # a hand-written SSD: a system-level binding names a component by its SSP name; the same file
    # without the annotation (as another tool writes it, or an older export) keeps the dotted names
    s = System("n", {"a.fo": ComponentSpec("a.fo", str(c_fmus["FirstOrder"]), {"k": 2.0})}, [])
    write_ssp(s, tmp_path / "n.ssd", {"stop": 1.0, "step": 0.01})
    text = (tmp_path / "n.ssd").read_text()
    binding = ('<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
               f'{parameter_set({"a_fo.T": 0.25})}</ssd:ParameterValues></ssd:ParameterBinding>'
               '</ssd:ParameterBindings>')
    (tmp_path / "n.ssd").write_text(text.replace("<ssd:Elements>", f"{binding}<ssd:Elements>", 1))
    back, _ = read_ssp(tmp_path / "n.ssd")
    assert back.components["a.fo"].parameters == {"k": 2.0, "T": 0.25}
    tree = ET.parse(tmp_path / "n.ssd")
    sysel = tree.getroot().find(f"{{{SSD}}}System")
    sysel.remove(sysel.find(f"{{{SSD}}}Annotations"))
    sysel.find(f"{{{SSD}}}Elements/{{{SSD}}}Component").set("name", "a.fo")
    sysel.find(f"{{{SSD}}}ParameterBindings").clear()  # "a_fo.T" would name no component now
    tree.write(tmp_path / "n.ssd")
    assert "formation-cosim.names" not in (tmp_path / "n.ssd").read_text()
    assert list(read_ssp(tmp_path / "n.ssd")[0].components) == ["a.fo"]
    clash = System("c", {n: ComponentSpec(n, str(c_fmus["Gain"]), {}) for n in ("g.1", "g_1")}, [])
    with pytest.raises(SystemDescriptionError, match="would both be named 'g_1'"):
        write_ssp(clash, tmp_path / "clash.ssp")


@pytest.mark.parametrize("model", ["FirstOrder", "Counter"])
def test_run_an_fmu_alone_as_fmpy_simulate_does(model, c_fmus, tmp_path, capsys):
    """``formation run model.fmu``: the FMU alone with its default experiment and its start
    values, as ``fmpy simulate`` runs it (fmpy: an FMU this project did not write, a host it
    did not write); ``formation info`` lists what fmpy reads in its model description."""
    fmu = c_fmus[model]
    assert main(["run", str(fmu), "--out", str(tmp_path / "out"), "--no-figures"]) == 0
    ours = results(tmp_path / "out" / model / "results.csv")
    md = fmpy.read_model_description(str(fmu))
    de = md.defaultExperiment
    ref = fmpy.simulate_fmu(str(fmu), output_interval=float(de.stepSize))
    assert len(ours["time"]) == len(ref) and ours["time"][-1] == pytest.approx(float(de.stopTime))
    for name in ref.dtype.names[1:]:
        np.testing.assert_allclose(ours[f"{model}.{name}"], ref[name].astype(float), rtol=0, atol=1e-12,
                                   err_msg=name)
    capsys.readouterr()
    assert main(["info", str(fmu), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["default_experiment"]["stop"] == float(de.stopTime)
    theirs = {v.name: (v.causality, v.type) for v in md.modelVariables}
    assert {v["name"]: (v["causality"], v["type"]) for v in info["variables"]} == theirs
    assert main(["validate", str(fmu)]) == 0
