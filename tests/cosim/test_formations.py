"""Generated formations through the co-simulation of the FMUs: stars, chains and trees whose
robots keep apart (the closest approach over the run from the recorded poses, against the bound
min_spacing), the ones that cannot be held refused in one line, and a scenario file holding
per-follower geometry and parameter values that Python builds without a file, byte for byte.
The full table (150 s, 5, 10 and 30 robots): ``python scripts/formations.py``."""

import subprocess
import sys

import pytest

import formation_cosim as fc

pytestmark = pytest.mark.cosim


def formation(*args):
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], capture_output=True, text=True,
                          timeout=600)


@pytest.mark.parametrize("topology,n", [("star", 5), ("star", 10), ("chain", 5), ("tree", 5), ("tree", 10)])
def test_generated_formations_keep_their_robots_apart(fmu_dir, topology, n):
    sc = fc.load("attack_free", stop=20.0).replace(name=f"{topology}{n}", formation={"robots": n, "topology": topology})
    r = fc.run(sc, fmus=fmu_dir, figures=False)
    assert r.ok, r.summary["error"]
    ca = r.summary["closest_approach"]
    # the bound, and the robots' distinct places (at least 1.4 m apart) less the initial transient
    assert ca["distance"] >= sc.formation.min_spacing and ca["every_row"] == 1, ca
    assert len(r.summary["robots"]) == n


@pytest.mark.parametrize("topology,n,needle", [
    ("chain", 10, "f9: the leader's accelerations reach it amplified about 512 times"),
    ("tree", 30, "f17: the leader's accelerations reach it amplified about 198 times"),
    ("chain", 30, "f29: the leader's accelerations reach it amplified about 5.37e+08 times")])
def test_formations_that_cannot_be_held_are_refused_in_one_line(tmp_path, fmu_dir, topology, n, needle):
    f = tmp_path / "sc.toml"
    f.write_text(f'[formation]\nrobots = {n}\ntopology = "{topology}"\n')
    for cmd in ("validate", "run"):
        p = formation(cmd, str(f), "--fmus", str(fmu_dir), "--out", str(tmp_path / "o"))
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and f"{f}: [formation]: {needle}" in lines[0], p.stderr
        assert "string stable" in lines[0] and "max_amplification" in lines[0]
    assert not (tmp_path / "o" / "sc").exists()


def test_stacked_followers_are_refused_in_the_file_and_through_set(tmp_path, fmu_dir):
    f = tmp_path / "sc.toml"
    f.write_text('[formation]\nrobots = 3\ntopology = "star"\n[formation.followers.f2]\nbearing = -120.0\n')
    p = formation("validate", str(f), "--fmus", str(fmu_dir))
    assert p.returncode == 2 and "f1 and f2 are placed 0 m apart" in p.stderr and len(p.stderr.splitlines()) == 1
    # the right wing's f2 put back onto the leader by its controller's parameters
    p = formation("run", "attack_free", "--stop", "1", "--set", "f2.ctrl.geom.L_d=2.498", "--set",
                  "f2.ctrl.geom.psi_d=0.7661", "--fmus", str(fmu_dir), "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "leader and f2 are placed 0.000157 m apart" in p.stderr, p.stderr


SCENARIO = '''name = "mine"
title = "a star of four, one follower further out, a gain changed"
[formation]
robots = 4
topology = "star"
[formation.followers.f3]
separation = 3.5
bearing = 150.0
[run]
stop = 10.0
[parameters."f1.ctrl"]
"gain.k1" = 3.5
[parameters."leader.plant"]
"robot.mu1" = 0.25
'''


def test_a_scenario_file_with_geometry_and_parameters_is_built_in_python_byte_for_byte(tmp_path, fmu_dir):
    f = tmp_path / "mine.toml"
    f.write_text(SCENARIO)
    p = formation("run", str(f), "--out", str(tmp_path / "cli"), "--fmus", str(fmu_dir), "--no-figures", "-q")
    assert p.returncode == 0, p.stderr
    sc = fc.load("attack_free").replace(
        name="mine", run={"stop": 10.0},
        formation={"robots": 4, "topology": "star", "followers": {"f3": {"separation": 3.5, "bearing": 150.0}}},
        parameters={"f1.ctrl": {"gain.k1": 3.5}, "leader.plant": {"robot.mu1": 0.25}})
    fc.run(sc, tmp_path / "py", fmus=fmu_dir, figures=False)
    cli, py = (tmp_path / "cli" / "mine" / "results.csv").read_bytes(), (tmp_path / "py" / "results.csv").read_bytes()
    assert cli == py
    # and the file's values are in force: the same run without them differs
    plain = fc.run(fc.load("attack_free", stop=10.0).replace(name="mine", formation={"robots": 4, "topology": "star"}),
                   fmus=fmu_dir, figures=False)
    ours = fc.run(sc, fmus=fmu_dir, figures=False)
    gap = abs(ours.column("f3.plant.pose.y")[-1] - plain.column("f3.plant.pose.y")[-1])
    assert gap > 0.5  # 3.5 m at 150 deg, not the wedge's place


def test_parameters_tables_are_checked(tmp_path):
    for text, needle in (('[parameters]\nx = 1\n', '"x" must be a table [parameters."x"]'),
                         ('[parameters."f1.ctrl"]\ngain.k1 = 3.5\n', '"gain" is a table; quote a variable name'),
                         ('[parameters."f1.ctrl"]\n"gain.k1" = [1, 2]\n', "expected a finite number"),
                         ('[formation.followers.f1]\nspin = 1\n', "expected separation = <m> and/or bearing"),
                         ('[formation.followers.f7]\nbearing = 10\n', "no follower named 'f7' (followers: f1, f2)"),
                         ('[formation.followers.f1]\nseparation = "2"\n', "separation: expected a number")):
        f = tmp_path / "sc.toml"
        f.write_text(text)
        p = formation("validate", str(f))
        assert p.returncode == 2 and needle in p.stderr and len(p.stderr.strip().splitlines()) == 1, (text, p.stderr)
