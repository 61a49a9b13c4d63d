"""Errors name the user's files (never a temporary or staging folder); an SSP reads only its
own files; a full disk never publishes "ok"; a file that is not a CAN database is one line.
Each through the real CLI."""

import json
import os
import subprocess
import sys

import pytest

from tests.robust.bad_inputs import (
    DIVERGING_CHAIN,
    OUTSIDE,
    broken_library,
    fmu_folder_with,
    no_binaries,
    ssp_file,
)
from tests.robust.test_bad_input import formation, one_line_exit_2

pytestmark = pytest.mark.robust


def test_an_ssp_names_only_its_own_files_unless_a_folder_is_allowed(tmp_path, fmu_dir):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "ReferenceCart.fmu").write_bytes((fmu_dir / "ReferenceCart.fmu").read_bytes())
    out_of = ssp_file(tmp_path / "outside.ssp", fmu_dir, {"cart": "ReferenceCart"},
                      sources={"cart": OUTSIDE + str(elsewhere / "ReferenceCart.fmu").lstrip("/")})
    passwd = ssp_file(tmp_path / "passwd.ssp", fmu_dir, {"cart": "ReferenceCart"},
                      sources={"cart": OUTSIDE + "etc/passwd"})
    for ssp in (out_of, passwd):
        for cmd in (["validate", str(ssp)], ["run", str(ssp), "--out", str(tmp_path / "o")]):
            p = formation(*cmd)
            one_line_exit_2(p, "is outside the package", f"{ssp.name}!SystemStructure.ssd: component 'cart'")
            assert "/etc/passwd:" not in p.stderr and "not an FMU" not in p.stderr
    assert not (tmp_path / "o").exists()
    # a folder the user means: --ssp-path (or FORMATION_SSP_PATH)
    ok = formation("validate", "--ssp-path", str(elsewhere), str(out_of))
    assert ok.returncode == 0 and "ok" in ok.stdout, ok.stderr
    env = {**os.environ, "FORMATION_SSP_PATH": str(elsewhere)}
    ran = subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", str(out_of), "--stop", "0.5", "--out",
                          str(tmp_path / "o")], capture_output=True, text=True, env=env, timeout=120)
    assert ran.returncode == 0, ran.stderr


def test_an_ssp_connection_to_a_missing_input_names_the_ssp(tmp_path, fmu_dir):
    ssp = ssp_file(tmp_path / "dangling.ssp", fmu_dir, {"cart": "ReferenceCart", "ctrl": "LeaderController"},
                   connections=[(("cart", "pose.x"), ("ctrl", "y.nonexistent"))])
    for cmd in (["validate", str(ssp)], ["run", str(ssp), "--out", str(tmp_path / "o")]):
        one_line_exit_2(formation(*cmd), "no input named 'y.nonexistent'", "dangling.ssp!SystemStructure.ssd")


@pytest.mark.parametrize("mutate", [no_binaries, broken_library], ids=["no binaries", "broken .so"])
def test_an_fmu_that_does_not_load_is_named_as_the_user_gave_it(tmp_path, fmu_dir, mutate):
    fmus = fmu_folder_with(fmu_dir, tmp_path / "my fmus", "RobotPlant", mutate)
    p = formation("run", "attack_free", "--stop", "0.1", "--fmus", str(fmus), "--out", str(tmp_path / "o"))
    one_line_exit_2(p, "cannot be loaded on this platform", f"{fmus / 'RobotPlant.fmu'}")
    assert "formation_fmu_" not in p.stderr and os.sep + "tmp" + os.sep + "formation" not in p.stderr


def test_serve_dbc_that_is_not_a_can_database(tmp_path, fmu_dir):
    for name, text in (("notes.txt", "hello"), ("garbage.dbc", "hello\n")):
        f = tmp_path / name
        f.write_text(text)
        p = formation("serve", "--can", "--interface", "virtual", "--channel", "t", "--dbc", str(f), "--fmus",
                      str(fmu_dir), "leader.ctrl=LeaderController")
        one_line_exit_2(p, "not a usable CAN database", str(f))


def test_a_diverging_chain_blames_the_component_that_diverged(tmp_path, fmu_dir):
    text, setting = DIVERGING_CHAIN
    f = tmp_path / "chain10.toml"
    f.write_text(text)
    p = formation("run", str(f), "--set", setting, "--fmus", str(fmu_dir), "--out", str(tmp_path / "o"))
    failed = [ln for ln in p.stdout.splitlines() if "FAILED" in ln]
    assert p.returncode == 1 and len(failed) == 1 and "Traceback" not in p.stderr, (p.stdout, p.stderr[-2000:])
    # the controller's torque is NaN; the attacker that forwards it is not the culprit
    assert "component 'f9.ctrl' failed at t=0.01 s" in failed[0], failed[0]


@pytest.fixture()
def small_disk(tmp_path, request):
    """A tmpfs of the size the test is marked with (root only: CI runs the suite as root)."""
    if os.geteuid() != 0:
        pytest.fail("the full-disk test mounts a tmpfs: run the suite as root (as .ci/run does)")
    mnt = tmp_path / "disk"
    mnt.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={request.param}", "tmpfs", str(mnt)], check=True)
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=False)


@pytest.mark.parametrize("small_disk", ["300k"], indirect=True)  # the results (~100 kB) fit, the figures not
def test_a_full_disk_while_drawing_keeps_the_results_and_never_says_ok(small_disk, fmu_dir):
    out = small_disk / "o"
    p = formation("run", "attack_free", "--stop", "3", "--fmus", str(fmu_dir), "--out", str(out))
    line = [ln for ln in (p.stdout + p.stderr).splitlines() if "attack_free" in ln and "report" not in ln]
    assert p.returncode != 0 and "Traceback" not in p.stderr, (p.stdout, p.stderr[-2000:])
    assert len(line) == 1 and "results kept, figures could not be written: No space left on device" in line[0], line
    assert str(out / "attack_free") in line[0] and ".partial" not in p.stdout + p.stderr
    folder = out / "attack_free"
    rows = (folder / "results.csv").read_text().splitlines()
    times = [float(r.split(",")[0]) for r in rows[1:]]
    assert times[0] == 0.0 and times[-1] == 3.0 and len(times) == 61  # every recorded row: 0..3 s, 50 ms
    for name in ("summary.json", "metadata.json"):  # rewritten with the truth, or removed
        if (folder / name).exists():
            record = json.loads((folder / name).read_text())
            assert record["status"] == "error" and "figures could not be written" in record["error"]
    assert not (folder / "figures").exists()
    assert not [d for d in out.iterdir() if d.name.startswith(".")]  # no staging folder left


@pytest.mark.parametrize("small_disk", ["150k"], indirect=True)  # one run's results fit, not two
def test_a_full_disk_on_the_second_run_names_the_results_folder(small_disk, fmu_dir):
    out = small_disk / "o"
    first = formation("run", "attack_free", "--stop", "3", "--fmus", str(fmu_dir), "--out", str(out))
    assert first.returncode != 0 and "figures could not be written" in first.stdout + first.stderr
    kept = (out / "attack_free" / "results.csv").read_bytes()
    second = formation("run", "attack_free", "--stop", "3", "--fmus", str(fmu_dir), "--out", str(out))
    said = second.stdout + second.stderr
    assert second.returncode != 0 and "Traceback" not in said, said[-2000:]
    assert f"{out / 'attack_free'}" in said and ".partial" not in said, said
    assert "No space left on device" in said
    assert (out / "attack_free" / "results.csv").read_bytes() == kept  # the earlier results as they were


def test_a_reader_that_stops_reading_gets_no_traceback(tmp_path):
    """`formation info --json | head`: the pipe closes under a 120 kB answer; exit 141, stderr empty."""
    import subprocess
    import sys

    f = tmp_path / "s100.toml"
    f.write_text('[formation]\nrobots = 100\ntopology = "star"\n')
    p = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "info", str(f), "--json"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    assert p.stdout.read(3) == b'{\n '
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 141 and err == "", err


def test_validate_reads_a_campaign_file_as_a_campaign(tmp_path):
    import subprocess
    import sys

    def validate(f):
        return subprocess.run([sys.executable, "-m", "orchestrator.cli", "validate", str(f)], capture_output=True,
                              text=True, timeout=120)

    good, bad = tmp_path / "mini.toml", tmp_path / "bad.toml"
    good.write_text('[campaign]\nscenario = "attack_free"\nstop = 20.0\n[sweep]\nonset = [12.0, 14.0]\n')
    bad.write_text('[campaign]\nscenario = "attack_free"\n[calibration]\nruns = "8"\n')
    p = validate(good)
    assert p.returncode == 0 and f"{good}: ok (campaign mini:" in p.stdout and "unknown key" not in p.stderr, p.stderr
    p = validate(bad)
    assert p.returncode == 2 and p.stderr.strip() == f"formation: error: {bad}: [calibration] runs: expected an " \
                                                     "integer, got str '8'", p.stderr


def test_a_single_fmu_takes_its_variable_names_alone_as_fmpy_does(tmp_path, fmu_dir):
    """`formation run RobotPlant.fmu --set torque.tau_v=1.0` (no component prefix) gives what
    `fmpy.simulate_fmu(start_values={"torque.tau_v": 1.0})` gives, to the last bit."""
    import subprocess
    import sys

    import fmpy
    import numpy as np

    fmu = fmu_dir / "RobotPlant.fmu"
    p = subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", str(fmu), "--stop", "0.5", "--set",
                        "torque.tau_v=1.0", "--out", str(tmp_path), "--no-figures", "-q"], capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    ours = np.genfromtxt(tmp_path / "RobotPlant" / "results.csv", delimiter=",", names=True)
    ref = fmpy.simulate_fmu(str(fmu), stop_time=0.5, start_values={"torque.tau_v": 1.0}, output_interval=0.01,
                            output=["pose.x"])
    assert len(ours) == len(ref) == 51 and np.array_equal(ours["RobotPlantposex"], ref["pose.x"])
    assert ref["pose.x"][-1] > 0.01  # the torque acted
