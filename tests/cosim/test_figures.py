"""The figures read back as data (the JSON written from the drawn artists next to each figure):
the threshold where the scenario sets it, alarm markers at the FMUs' alarm times, the arming
line, the attack windows, log axes without a clamped floor; 150 dpi PNG, SVG; the
self-contained HTML report."""

import json
import re
import struct

import numpy as np
import pytest

from orchestrator.model.scenario import load_scenario, resolve
from orchestrator.report.figures import write_report
from orchestrator.run.runner import run_scenario

pytestmark = pytest.mark.cosim


def _lines(fig_json, axes=0):
    return json.loads(fig_json.read_text())["axes"][axes]


def _png_size(path):
    with open(path, "rb") as f:
        head = f.read(24)
    return struct.unpack(">II", head[16:24])


def test_figures_show_thresholds_alarms_arming_and_attack_windows(fmu_dir, tmp_path):
    sc = load_scenario(resolve("paper1_case3")).replace(run={"stop": 105.0})
    oc = run_scenario(sc, tmp_path / "c3", fmu_dir)
    figs = tmp_path / "c3" / "figures"
    ax = _lines(figs / "residual_norms.json")
    labels = {ln["label"]: ln for ln in ax["lines"]}
    assert labels[f"threshold {sc.detector.threshold:g}"]["y"] == [sc.detector.threshold] * 2
    assert labels["detectors armed"]["x"] == [sc.detector.arm_time] * 2
    for r, info in oc.summary["robots"].items():
        marker = next(ln for ln in ax["lines"] if ln["label"].startswith(f"{r} alarm "))
        assert marker["x"] == [info["alarm_time"]] and marker["marker"] == "v"
    assert ax["yscale"] == "log"
    for ln in ax["lines"]:  # nothing drawn at or below zero: no clamped floor
        assert ln.get("y_range") is None or ln["y_range"][0] > 0
    spans = sorted(s["x"][0] for s in ax["spans"])
    assert spans == sorted(a.onset for a in sc.attacks)
    # overlapping windows told apart: one legend entry per attacked robot
    assert sorted(s["label"] for s in ax["spans"]) == sorted(f"actuator attack on {a.robot}" for a in sc.attacks)
    # mitigation marked where it acts, on the residuals too: 5 s after each robot's alarm
    for r, info in oc.summary["robots"].items():
        on = [ln for ln in ax["lines"] if ln["label"].startswith(f"{r} mitigation on ")]
        if info["alarm_time"] is not None and info["alarm_time"] + sc.mitigation.delay < sc.run.stop - 0.1:
            assert on and on[0]["x"][0] == pytest.approx(info["alarm_time"] + sc.mitigation.delay, abs=0.06), r
        else:
            assert not on, r
    traj = _lines(figs / "trajectories.json")
    crosses = [ln for ln in traj["lines"] if ln["marker"] == "x"]
    # the onset on each attacked robot, at its own onset (case 3 attacks all three), in the legend
    assert sorted(ln["label"] for ln in crosses) == sorted(f"{a.robot}: attack onset ({a.onset:g} s)"
                                                          for a in sc.attacks)
    assert all(ln["label"] in traj["legend"] for ln in crosses)
    for a in sc.attacks:
        k = int(np.searchsorted(oc.result.time, a.onset))
        cross = next(ln for ln in crosses if ln["label"].startswith(f"{a.robot}:"))
        assert cross["x"] == [oc.result.column(f"{a.robot}.plant.pose.x")[k]]
    # legends beside the data, not over it; no hatches over the curves
    for name in ("residual_norms", "trajectories", "aux_residual_norms", "tracking_error_norms"):
        for axes in json.loads((figs / f"{name}.json").read_text())["axes"]:
            assert axes["legend_over_data"] is False, name
            assert all(not sp["hatch"] for sp in axes["spans"]), name
    assert sc.title in ax["title"]
    aux = {ln["label"]: ln for ln in _lines(figs / "aux_residual_norms.json")["lines"]}
    assert aux[f"threshold {sc.aux_detector.threshold:g}"]["y"] == [sc.aux_detector.threshold] * 2
    nn = _lines(figs / "nn_weight_norms.json")
    starts = [ln for ln in nn["lines"] if " mitigation on " in ln["label"]]
    assert starts and all(ln["x"][0] >= 85.0 for ln in starts)  # 5 s after the first alarm (80 s)
    for name in ("residual_norms", "trajectories", "tracking_error_norms"):
        assert _png_size(figs / f"{name}.png")[0] >= 1000 and (figs / f"{name}.svg").stat().st_size > 5000
    assert "SI units" in ax["ylabel"] and "mixed" not in ax["ylabel"]


def test_covert_figures_and_the_html_report(fmu_dir, tmp_path):
    sc = load_scenario(resolve("paper2_covert2")).replace(run={"stop": 85.0})
    oc = run_scenario(sc, tmp_path / "cv", fmu_dir)
    figs = tmp_path / "cv" / "figures"
    data = json.loads((figs / "covert_trajectory.json").read_text())
    traj = {ln["label"]: ln for ln in data["axes"][0]["lines"]}
    assert "f1: true" in traj and "f1: what its sensors report" in traj
    # the report drawn over the cart's line (it follows it), and below, how far it is from the truth
    assert traj["f1: what its sensors report"]["linestyle"] == "--" and traj["reference cart"]["linestyle"] == "-"
    gap = data["axes"][1]["lines"][0]
    assert gap["label"] == "f1: true - reported position" and gap["y_range"][1] > 1.0  # metres apart by 85 s
    assert data["axes"][0]["legend_over_data"] is False
    aux = _lines(figs / "aux_residual_norms.json")
    marker = next(ln for ln in aux["lines"] if ln["label"].startswith("f1 alarm "))
    assert marker["x"] == [oc.summary["robots"]["f1"]["aux_alarm_time"]]
    cov = _lines(figs / "covert_estimation_error.json")
    assert cov["ylabel"] and cov["yscale"] == "log"
    # exact zeros visible on a log axis: f2's aux residual is exactly zero (its aux system at
    # rest), drawn on the "= 0" line a decade below every positive value, not left out
    assert (oc.result.column("f2.aux.residual.norm") == 0).any()
    zero = next(ln for ln in aux["lines"] if ln["label"].startswith("= 0"))
    f2 = next(ln for ln in aux["lines"] if ln["label"] == "f2")
    assert f2["y_range"][0] == zero["y"][0] > 0
    positive = oc.result.column("f2.aux.residual.norm")
    assert zero["y"][0] * 10 <= positive[positive > 0].min()  # a decade below every positive value
    report = write_report([oc.summary], tmp_path, {sc.name: oc.figures})
    order = [m for m in re.findall(r"figures/(\w+)\.png", report.read_text())]
    html = report.with_suffix(".html").read_text()
    images = re.findall(r'<img [^>]*src="([^"]{0,40})', html)
    assert len(images) == len(oc.figures) and all(s.startswith("data:image/png;base64,") for s in images)
    assert "<table>" in html and "paper2_covert2" in html
    assert order.index("trajectories") < order.index("tracking_error_norms") < order.index("residual_norms") \
        < order.index("aux_residual_norms") < order.index("covert_estimation_error"), order


def test_no_figures_writes_results_summary_and_report_without_figures(fmu_dir, tmp_path, capsys):
    """`--no-figures`: the results, the summary and the report, no figures folder; with
    figures they are drawn into the published folder after the results."""
    from orchestrator.cli import main

    out = tmp_path / "o"
    assert main(["run", "paper2_covert1", "--stop", "2", "--no-figures", "--out", str(out),
                 "--fmus", str(fmu_dir)]) == 0
    run = out / "paper2_covert1"
    assert (run / "summary.json").is_file() and (run / "results.csv").is_file() and not (run / "figures").exists()
    assert (out / "report.md").is_file() and "paper2_covert1: ok" in capsys.readouterr().out
    oc = run_scenario(load_scenario(resolve("paper2_covert1")).replace(run={"stop": 2.0}), tmp_path / "f", fmu_dir)
    assert oc.figures and all(f.parent == tmp_path / "f" / "figures" and f.is_file() for f in oc.figures)


def test_paper_style_the_comparison_on_the_true_error_and_one_panel_per_channel(fmu_dir, tmp_path, capsys):
    """``--style paper``: a journal column (3.5 in), no titles, PDF too. The mitigation
    comparison draws the TRUE tracking error, read back from the runs' MCAP files: the mean of
    its linear inset's last 20 s is the table's number (the summary's, computed from the run in
    memory), for every robot and both runs. The estimation error per
    channel: one panel per state channel, each in its physical unit."""
    from orchestrator.cli import main

    out = tmp_path / "p"
    assert main(["run", "paper1_case3", "paper1_case3_nomit", "--stop", "100", "--style", "paper", "-q",
                 "--out", str(out), "--fmus", str(fmu_dir), "--format", "mcap"]) == 0  # the comparison reads MCAP
    figs = out / "paper1_case3" / "figures"
    for fj in figs.glob("*.json"):
        data = json.loads(fj.read_text())
        assert data["size_in"][0] == 3.5 and all(ax["title"] == "" for ax in data["axes"] if not ax["inset"]), fj
        assert fj.with_suffix(".pdf").stat().st_size > 5000 and fj.with_suffix(".svg").is_file()
    cmp_ = json.loads((out / "paper1_case3_vs_paper1_case3_nomit.json").read_text())
    main_ax, inset = cmp_["axes"][0], cmp_["axes"][1]
    assert not main_ax["inset"] and main_ax["yscale"] == "log" and "true" in main_ax["ylabel"]
    assert inset["inset"] and inset["yscale"] == "linear" and inset["xlim"] == [80.0, 100.0]
    summaries = {n: json.loads((out / n / "summary.json").read_text()) for n in ("paper1_case3", "paper1_case3_nomit")}
    lines = {ln["label"]: ln for ln in inset["lines"]}
    for name, what in (("paper1_case3", "mitigated"), ("paper1_case3_nomit", "unmitigated")):
        for r, info in summaries[name]["robots"].items():
            assert lines[f"_{r}, {what}"]["y_mean"] == pytest.approx(info["mean_tracking_error_last_20s"], rel=1e-12)
    labelled = {ln["label"] for ln in main_ax["lines"] if not ln["label"].startswith("_")}
    on = [i["alarm_time"] + 5.0 for i in summaries["paper1_case3"]["robots"].values() if i["alarm_time"] is not None]
    assert set(main_ax["legend"]) == labelled and sum("mitigation on" in x for x in labelled) == len(on) == 2
    ch = json.loads((figs / "estimation_error_channels.json").read_text())["axes"]
    units = [ax["ylabel"].rsplit("[", 1)[1].rstrip("]") for ax in ch]
    assert units == ["m", "m", "rad", "rad", "m/s", "rad/s"] and all(ax["yscale"] == "symlog" for ax in ch)
    assert not any("mixed" in ax["ylabel"] for ax in ch)
    leader_x = next(ln for ln in ch[0]["lines"] if ln["label"] == "leader")
    from orchestrator.report.compare import load_results

    assert leader_x["points"] == len(load_results(out / "paper1_case3").time) == 2001
