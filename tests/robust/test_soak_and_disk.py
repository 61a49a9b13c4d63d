"""The short version of scripts/soak.py (the full one: 200 runs, 10 signals of each kind), and
a run on a full disk: one error, earlier results intact; a disk that fills while the journal
becomes results.mcap or results.parquet: one line, the journal kept."""

import json
import os
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_short_soak_runs_and_signals(fmu_dir):
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "soak.py"), "--runs", "6", "--signals", "2",
                        "--fmus", str(fmu_dir)], capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-2000:]
    assert "soak_local 0: 3, soak_zenoh 0: 3" in p.stdout and "SIGINT ok: 2, SIGTERM ok: 2" in p.stdout


@pytest.fixture()
def small_disk(tmp_path):
    """A 6 MiB tmpfs (root only: CI and this machine run the tests as root)."""
    if os.geteuid() != 0:
        pytest.fail("the disk-full test mounts a tmpfs: run the suite as root (as .ci/run does)")
    mnt = tmp_path / f"disk-{uuid.uuid4().hex[:6]}"
    mnt.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=6m", "tmpfs", str(mnt)], check=True)
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_full_disk_one_error_earlier_results_intact(small_disk, fmu_dir):
    sc = small_disk / "s.toml"
    sc.write_text('name = "s"\n[run]\nstop = 5.0\n')
    run = [sys.executable, "-m", "orchestrator.cli", "run", str(sc), "--out", str(small_disk / "out"),
           "--fmus", str(fmu_dir)]
    assert subprocess.run(run, capture_output=True, timeout=300).returncode == 0
    d = small_disk / "out" / "s"
    before = {f: (d / f).read_bytes() for f in ("results.csv", "summary.json", "metadata.json")}
    # fill the disk but for 64 KiB; a longer run then cannot write its rows
    free = os.statvfs(small_disk).f_bavail * os.statvfs(small_disk).f_frsize
    with open(small_disk / "filler", "wb") as f:
        f.write(bytes(max(0, free - (64 << 10))))
    sc.write_text('name = "s"\n[run]\nstop = 60.0\n')
    p = subprocess.run(run, capture_output=True, text=True, timeout=300)
    err = p.stderr.strip().splitlines()
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr[-2000:]
    assert "s: FAILED:" in p.stdout and "No space left on device" in p.stdout and "left as they were" in p.stdout
    assert not err or len(err) == 1
    after = {f: (d / f).read_bytes() for f in before}
    assert after == before  # the earlier results are untouched and readable
    assert json.loads(after["summary.json"])["status"] == "ok"
    assert not list((small_disk / "out").glob(".s.partial-*"))  # the staging folder was removed


@pytest.mark.parametrize("fmt", ["mcap", "parquet"])
def test_full_disk_while_converting_keeps_the_journal(fmt, small_disk, fmu_dir, tmp_path):
    # 200 KiB left: the journal of a 5 s run (150 KB of results.csv) fits, results.<fmt> then does not
    sc = small_disk / "s.toml"
    sc.write_text(f'name = "s"\n[run]\nstop = 5.0\nformat = "{fmt}"\n')
    free = os.statvfs(small_disk).f_bavail * os.statvfs(small_disk).f_frsize
    with open(small_disk / "filler", "wb") as f:
        f.write(bytes(max(0, free - (200 << 10))))
    p = subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", str(sc), "--out", str(small_disk / "out"),
                        "--fmus", str(fmu_dir)], capture_output=True, text=True, timeout=300)
    d = small_disk / "out" / "s"
    assert p.returncode == 1 and "Traceback" not in p.stderr + p.stdout, p.stderr[-2000:]
    assert len(p.stderr.strip().splitlines()) <= 1, p.stderr
    line = next(ln for ln in p.stdout.splitlines() if ln.startswith("s: "))
    assert f"{d}: results.{fmt} cannot be written" in line and "No space left on device" in line, line
    assert "rows are kept in results.csv" in line and ".partial" not in p.stdout + p.stderr, line
    assert sorted(f.name for f in d.iterdir()) == ["metadata.json", "results.csv", "summary.json"]
    summary = json.loads((d / "summary.json").read_text())
    assert summary["status"] == "error" and f"results.{fmt} cannot be written" in summary["error"]
    assert json.loads((d / "metadata.json").read_text())["status"] == "error"
    # the journal holds every row, as the same run as CSV on a disk with room writes them
    sc_csv = tmp_path / "s.toml"
    sc_csv.write_text('name = "s"\n[run]\nstop = 5.0\n')
    subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", str(sc_csv), "--out", str(tmp_path / "out"),
                    "--fmus", str(fmu_dir), "--no-figures"], check=True, capture_output=True, timeout=300)
    assert (d / "results.csv").read_bytes() == (tmp_path / "out" / "s" / "results.csv").read_bytes()


def test_concurrent_first_runs_share_one_fmu_build(tmp_path):
    # two first runs at once on an empty FMU cache: one builds, the other waits for it
    sc = tmp_path / "s.toml"
    sc.write_text('name = "s"\n[run]\nstop = 0.5\n')
    env = dict(os.environ, FORMATION_FMU_CACHE=str(tmp_path / "cache"))
    procs = [subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", str(sc), "--out",
                               str(tmp_path / f"o{i}")], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True) for i in range(3)]
    outs = [p.communicate(timeout=300)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0], outs
    builds = list((tmp_path / "cache").iterdir())
    assert len([b for b in builds if b.is_dir()]) == 1
    assert not list((tmp_path / "cache").glob("*/*.part"))
