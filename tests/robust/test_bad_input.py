"""Bad input gets one line naming what and where, exit 2, no traceback; nothing is written
outside --out; a run never hangs on absurd sizes."""

import subprocess
import sys
import zipfile

import pytest

from tests.robust.bad_inputs import BAD_CAMPAIGNS, BAD_SCENARIOS


def formation(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], capture_output=True, text=True,
                          timeout=120, cwd=cwd)


def one_line_exit_2(p, needle, where):
    err = p.stderr.strip().splitlines()
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    assert len(err) == 1 and "Traceback" not in p.stderr, p.stderr[-2000:]
    assert needle in err[0] and where in err[0], err[0]


@pytest.mark.parametrize("case", sorted(BAD_SCENARIOS))
def test_bad_scenario_value_one_line_exit_2_in_validate_and_run(case, tmp_path, fmu_dir):
    text, needle = BAD_SCENARIOS[case]
    f = tmp_path / f"{case}.toml"
    f.write_text(text)
    for cmd in (["validate", "--fmus", str(fmu_dir), str(f)],
                ["run", str(f), "--out", str(tmp_path / "out"), "--fmus", str(fmu_dir)]):
        one_line_exit_2(formation(*cmd), needle, f.name)
    assert not (tmp_path / "out").exists() and not (tmp_path.parent / "x").exists()


def test_bad_files_and_cli_values(tmp_path, fmu_dir):
    binary = tmp_path / "bin.toml"
    binary.write_bytes(bytes(range(256)) * 4)
    one_line_exit_2(formation("validate", str(binary)), "not a text file", "bin.toml")
    ssp = tmp_path / "x.ssp"
    ssp.write_bytes(b"not a zip")
    one_line_exit_2(formation("run", str(ssp), "--out", str(tmp_path / "o")),
                    "not an SSP package (zip) nor an .ssd file", "x.ssp")
    # an SSD with a bad DefaultExperiment, and an empty system
    ssd = tmp_path / "bad.ssd"
    ns = 'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"'
    ssd.write_text(f'<ssd:SystemStructureDescription {ns} version="1.0" name="s"><ssd:System name="s"/>'
                   '<ssd:DefaultExperiment stopTime="soon"/></ssd:SystemStructureDescription>')
    one_line_exit_2(formation("validate", str(ssd)), "has no ssd:Component", "bad.ssd")
    # a zip bomb inside an .ssp: refused before extraction
    bomb = tmp_path / "bomb.ssp"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", "<x/>")
        with z.open("resources/big.bin", "w", force_zip64=True) as f:
            chunk = bytes(1 << 20)
            for _ in range(1100):
                f.write(chunk)
    assert bomb.stat().st_size < 5 << 20
    one_line_exit_2(formation("validate", str(bomb)), "more than the", "bomb.ssp")
    one_line_exit_2(formation("dbc", "paper2_covert2", "f1.ctrl", "--out", str(tmp_path / "x.dbc"), "--base-id", "zz",
                              "--fmus", str(fmu_dir)), "expected an integer", "--base-id")
    one_line_exit_2(formation("serve", "--zenoh", "--listen", "garbage", "--fmus", str(fmu_dir),
                              "leader.ctrl=LeaderController"), "not an endpoint", "--listen")
    # an FMU without binaries for this platform
    fmu = tmp_path / "nobin.fmu"
    with zipfile.ZipFile(fmu_dir / "RobotPlant.fmu") as zin, zipfile.ZipFile(fmu, "w") as zout:
        for item in zin.infolist():
            if not item.filename.startswith("binaries/linux64"):
                zout.writestr(item, zin.read(item.filename))
    from cosim_core.component import LocalFMU
    from cosim_core.errors import SystemDescriptionError

    with pytest.raises(SystemDescriptionError, match="cannot be loaded on this platform"):
        LocalFMU("p", fmu).setup(0.0, 1.0, {}, [], [])
    # an FMU whose library is garbage
    broken = tmp_path / "broken.fmu"
    with zipfile.ZipFile(fmu_dir / "RobotPlant.fmu") as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            zout.writestr(item, b"\x7fELF garbage" if item.filename.endswith(".so") else data)
    with pytest.raises(SystemDescriptionError, match="cannot be loaded on this platform"):
        LocalFMU("p", broken).setup(0.0, 1.0, {}, [], [])


def test_run_options_set_stop_quiet_version_and_an_unwritable_out(tmp_path, fmu_dir):
    import json

    out = tmp_path / "o"
    p = formation("run", "paper2_covert2", "--stop", "12", "--set", "f1.ctrl.detector.threshold=1e-9",
                  "--set", "f1.attacker.noise.x=0.01", "--out", str(out), "--fmus", str(fmu_dir))
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.splitlines()[0].startswith("paper2_covert2: ok") and "f1 10.00" in p.stdout  # the set threshold
    meta = json.loads((out / "paper2_covert2" / "metadata.json").read_text())
    assert meta["stop"] == 12.0 and meta["parameters"]["f1.ctrl"]["detector.threshold"] == 1e-9
    assert meta["parameters"]["f1.attacker"]["noise.x"] == 0.01
    q = formation("run", "attack_free", "--stop", "2", "-q", "--out", str(out), "--fmus", str(fmu_dir))
    assert q.returncode == 0 and q.stdout == "" and q.stderr == ""
    report = (out / "report.md").read_text()
    assert "paper2_covert2" in report and "attack_free" in report  # the folder's scenarios, both
    pq_run = formation("run", "attack_free", "--stop", "1", "--format", "parquet", "-q", "--out", str(tmp_path / "p"),
                       "--fmus", str(fmu_dir))
    assert pq_run.returncode == 0, pq_run.stderr[-2000:]
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / "p" / "attack_free" / "results.parquet")
    assert table.schema.field("f1.plant.pose.x").metadata[b"unit"] == b"m" and table.num_rows == 21
    assert not (tmp_path / "p" / "attack_free" / "results.csv").exists()
    assert meta["units"]["f1.plant.vel.v"] == "m/s"  # CSV: the units in metadata.json
    v = formation("--version")
    assert v.returncode == 0 and v.stdout.startswith("formation ") and "FMU core" in v.stdout
    one_line_exit_2(formation("run", "attack_free", "--set", "f9.ctrl.x=1", "--out", str(out), "--fmus",
                              str(fmu_dir)), "no component", "--set f9.ctrl.x=1")
    one_line_exit_2(formation("run", "attack_free", "--set", "nonsense", "--out", str(out)), "expected", "--set")
    one_line_exit_2(formation("export", "attack_free", "--out", str(tmp_path / "x.xml")), "not .xml", "x.xml")
    assert not (tmp_path / "x.xml").exists()
    blocker = tmp_path / "file"
    blocker.write_text("")
    t0 = __import__("time").monotonic()
    one_line_exit_2(formation("run", "attack_free", "--out", str(blocker / "sub"), "--fmus", str(fmu_dir)),
                    "cannot write there", "--out")
    assert __import__("time").monotonic() - t0 < 30  # refused before simulating 150 s


def test_bad_campaign_files_one_line_exit_2(tmp_path):
    cases = {"robot": ('[campaign]\nscenario = "attack_free"\n[sweep]\nrobot = ["f9"]\n', "not a robot"),
             "axis": ('[campaign]\nscenario = "attack_free"\n[sweep]\nonsett = [13.0]\n', "did you mean 'onset'"),
             "early": ('[campaign]\nscenario = "attack_free"\n[sweep]\nonset = [5.0]\n', "before the detectors"),
             "score": ('[campaign]\nscenario = "attack_free"\n[score]\nwindow = 0\n', "window"),
             "toml": ("x =", "not valid TOML"), "base": ('[campaign]\nscenario = "nope"\n', "no scenario named")}
    for name, (text, needle) in cases.items():
        f = tmp_path / f"{name}.toml"
        f.write_text(text)
        one_line_exit_2(formation("campaign", str(f), "--out", str(tmp_path / "o")), needle,
                        "" if name == "base" else f.name)


def test_every_number_of_a_campaign_file_refuses_a_string(tmp_path):
    # as [score] window always did: one line naming the file and the key; the same file with
    # the numbers unquoted loads (the string, not the value, is refused)
    import re

    from orchestrator.campaign.plan import load_campaign

    for name, (text, needle) in sorted(BAD_CAMPAIGNS.items()):
        f = tmp_path / f"{name}.toml"
        f.write_text(text)
        p = formation("campaign", str(f), "--out", str(tmp_path / "o"))
        one_line_exit_2(p, needle, f.name)
        assert "got str" in p.stderr, p.stderr
        f.write_text(re.sub(r'"([0-9.]+)"', r"\1", text))
        assert load_campaign(f).runs
    assert not (tmp_path / "o").exists()


def test_validate_takes_names_and_reports_every_bad_file_and_verbose_is_ours_only(tmp_path, fmu_dir):
    bad1, bad2 = tmp_path / "a.toml", tmp_path / "b.toml"
    bad1.write_text("[run]\nstop = -1.0\n")
    bad2.write_text("[detector]\nthreshold = 'x'\n")
    p = formation("validate", "--fmus", str(fmu_dir), "paper2_covert2", str(bad1), str(bad2))
    err = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(err) == 2 and "a.toml" in err[0] and "b.toml" in err[1], p.stderr
    assert "paper2_covert2: ok" in p.stdout
    v = formation("-v", "run", "attack_free", "--stop", "1", "-q", "--out", str(tmp_path / "o"), "--fmus", str(fmu_dir))
    assert v.returncode == 0 and "matplotlib" not in v.stderr and len(v.stderr) < 20000, v.stderr[-2000:]


def test_a_bad_flag_is_the_flags_error_and_logging_options_go_anywhere(tmp_path, fmu_dir):
    out = str(tmp_path / "o")
    one_line_exit_2(formation("run", "attack_free", "--stop", "-1", "--out", out, "--fmus", str(fmu_dir)),
                    "--stop -1:", "stop > start")
    one_line_exit_2(formation("run", "attack_free", "--step", "0", "--out", out, "--fmus", str(fmu_dir)),
                    "--step 0:", "outside")
    one_line_exit_2(formation("list", "--log-file", str(tmp_path / "no" / "such" / "x.log")), "--log-file", "no/such")
    log = tmp_path / "run.log"
    # the logging options after the command as before it; the log file gets this project's debug lines
    p = formation("run", "attack_free", "--stop", "0.2", "--out", out, "--fmus", str(fmu_dir), "--no-figures", "-q",
                  "--log-level", "debug", "--log-file", str(log))
    assert p.returncode == 0, p.stderr[-2000:]
    text = log.read_text()
    assert "INFO orchestrator.run.build: attack_free: 13 components" in text and "DEBUG cosim_core.master" in text
    p = formation("--log-level", "error", "list")
    assert p.returncode == 0 and "campaigns (formation campaign NAME):" in p.stdout and "detectors" in p.stdout


def test_an_fmu_whose_library_does_not_load_leaves_the_process_where_it_was(tmp_path, fmu_dir):
    """fmpy changes into an FMU's binaries folder to load its library and stays there when the
    load fails; that folder is removed with the extraction, and a process in a removed folder
    loads no FMU again (os.getcwd fails). The master puts the process back: one error, and the
    next run in the same process works."""
    import os

    from cosim_core import context
    from cosim_core.component import LocalFMU
    from cosim_core.errors import SystemDescriptionError

    bad = tmp_path / "ReferenceCart.fmu"
    with zipfile.ZipFile(fmu_dir / "ReferenceCart.fmu") as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            dst.writestr(item, b"not an ELF file" if item.filename.endswith("linux64/ReferenceCart.so") else data)
    cwd = os.getcwd()
    comp = LocalFMU("cart", str(bad))
    with pytest.raises(SystemDescriptionError, match="cannot be loaded on this platform"):
        comp.setup(0.0, 1.0, {}, [], [])
    assert os.getcwd() == cwd
    context.reset()  # the extraction folders go: the process must not be in one
    ok = LocalFMU("cart", str(fmu_dir / "ReferenceCart.fmu"))
    ok.setup(0.0, 1.0, {}, [], ["pose.x"])
    ok.step(0.0, 0.01)
    ok.terminate()
