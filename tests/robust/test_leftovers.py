"""Extraction folders of a process killed with SIGKILL (no exit handler ran) are removed by
the next process of this project; a live process's folders are left alone."""

import os
import signal
import subprocess
import sys
import time

import pytest

from cosim_core.safezip import sweep_stale

pytestmark = pytest.mark.robust

HOLD = """
import sys, time
from cosim_core.component import LocalFMU
from cosim_core.safezip import extracted_once
print(extracted_once(sys.argv[1]), flush=True)
time.sleep(600)
"""


def _holder(fmu, tmp):
    env = {**os.environ, "TMPDIR": str(tmp)}
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(fmu)], stdout=subprocess.PIPE, text=True, env=env)
    return p, p.stdout.readline().strip()


def test_a_sigkilled_process_leaves_nothing_after_the_next_start(fmu_dir, tmp_path):
    live, live_dir = _holder(fmu_dir / "RobotPlant.fmu", tmp_path)
    killed, killed_dir = _holder(fmu_dir / "RobotPlant.fmu", tmp_path)
    try:
        assert os.path.isdir(live_dir) and os.path.isdir(killed_dir)
        assert os.path.basename(killed_dir).startswith(f"formation_fmu_{killed.pid}-")
        killed.send_signal(signal.SIGKILL)
        killed.wait()
        assert os.path.isdir(killed_dir)  # no exit handler ran
        # legacy names (before the owner was in the name): only those untouched for a day go
        old, new = tmp_path / "formation_fmu_abc123", tmp_path / "formation_ssp_def456"
        old.mkdir(), new.mkdir()
        os.utime(old, (time.time() - 2 * 86400,) * 2)
        # the next process of the project: its first extraction sweeps
        env = {**os.environ, "TMPDIR": str(tmp_path)}
        subprocess.run([sys.executable, "-c", "import sys; from cosim_core.safezip import extracted_once; "
                        "extracted_once(sys.argv[1])", str(fmu_dir / "Attacker.fmu")], env=env, check=True)
        assert not os.path.exists(killed_dir) and not old.exists()
        assert os.path.isdir(live_dir) and new.exists()
        assert sweep_stale(tmp_path) == []  # nothing more to remove: the live one stays
    finally:
        live.kill()
        live.wait()


def test_an_extraction_folder_removed_under_a_running_process_is_extracted_again(fmu_dir):
    """pythonfmu reads an FMU's entry module from its extraction folder at every instantiation
    (its library stays loaded): a folder removed under the process (a sweep, by hand) gave
    "[ctor] findClass" for every later instance. The process extracts it again."""
    import shutil

    from cosim_core.component import LocalFMU
    from cosim_core.safezip import extracted_once

    path = str(fmu_dir / "ReferenceCart.fmu")
    first = LocalFMU("cart", path)
    first.setup(0.0, 1.0, {}, [], ["pose.x"])
    first.terminate()
    shutil.rmtree(extracted_once(path))
    again = LocalFMU("cart", path)
    again.setup(0.0, 1.0, {}, [], ["pose.x"])
    again.step(0.0, 0.01)
    again.terminate()
