"""The short version of scripts/link_faults.py: faults on the TCP link between `formation run`
and `formation serve --zenoh`, injected by the script's own proxy. Each run ends bit-identical
to the local run or with one line, never with a changed value on disk."""

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.robust

ROOT = Path(__file__).resolve().parents[2]


def test_resets_and_flipped_bytes_never_reach_the_results(fmu_dir):
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "link_faults.py"), "--quick", "--fmus", str(fmu_dir)],
                       capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stdout + p.stderr[-4000:]
    rows = [ln for ln in p.stdout.splitlines() if ln.startswith("| ") and not ln.startswith("| fault")]
    assert len(rows) == 4 and all("| yes |" in r for r in rows), p.stdout
    by_fault = {r.split(" | ")[0][2:]: r.split(" | ") for r in rows}
    assert by_fault["none"][3] == "identical" and by_fault["reset once"][3] == "identical"
    # 1 byte in 20,000 flipped on the replies: bad checksums counted and the run identical, or, when a
    # flip lands in Zenoh's own framing (no checksum there) and the link stalls past the lockstep
    # timeout, one line that names the link; never a changed value (the "rule kept" column)
    down = by_fault["1 byte in 20,000 flipped, down"]
    assert int(down[6]) > 0, down
    stalled = "no valid answer" in down[3] and "formation/links/leader.ctrl/rpc" in down[3]
    assert down[3] == "identical" or stalled, down
