"""The short version of scripts/soak.py (the full one: 200 runs, 10 signals of each kind), and
a run on a full disk: one error, earlier results intact."""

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
