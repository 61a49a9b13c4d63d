"""Start-up that waits for the other side (``start_timeout``): a master started before its CAN
node, its Zenoh server, the gateway and the node behind it, and its simulated drives starts
its run when they come up; one that never comes up ends the run with one line ("never
answered") within ``start_timeout``. Each side is its own process, started after the master
(scripts/late_start.py: 20 s there, 3 s here); then the lockstep timeout applies."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import can
import pytest

from bridges.can import CanNode, layout_for, status_frame
from bridges.can.frames import RESET, control_frame
from bridges.common import HostedComponent

ROOT = Path(__file__).resolve().parents[2]
DELAY, NEVER = 3.0, 3.0


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None,
                    reason="udp_multicast between processes runs in a network namespace: needs root and iproute2")
def test_a_master_started_first_waits_for_every_kind_of_other_side(fmu_dir):
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "late_start.py"), "--delay", str(DELAY), "--never",
                           str(NEVER), "--start-timeout", "60", "--stop", "1", "--fmus", str(fmu_dir)],
                          capture_output=True, text=True, timeout=900, cwd=ROOT)
    rows = [json.loads(ln) for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert rows and rows[-1]["cases"] == 10, proc.stdout[-3000:] + proc.stderr[-3000:]
    cases = {(r["side"], r["case"]): r for r in rows[:-1]}
    for side in ("zenoh", "can", "gateway", "odrive", "cia402"):
        late, never = cases[side, "late"], cases[side, "never"]
        # started DELAY s after the master, well inside its start_timeout: the run went through
        assert late["ok"] and late["exit"] == 0 and late["summary"], late
        assert late["master_wall_s"] > late["side_started_at_s"] >= DELAY, late
        # never started: one line saying so, after start_timeout and not long after it (the
        # master's own start, Python and the FMUs, is the rest)
        assert never["exit"] == 1 and len(never["lines"]) == 1 and "never answered" in never["lines"][0], never
        assert NEVER <= never["master_wall_s"] <= NEVER + 30, never
    assert proc.returncode == 0, rows[-1]


def test_a_node_answers_a_repeated_reset_from_its_cache_and_no_other(fmu_dir):
    """The master sends RESET again until it hears the answer: a node that answered the first
    one (the answer lost or late) answers the same RESET again, identically, without a second
    setup; a RESET with another counter during the run is still refused."""
    from cosim_core.component import LocalFMU

    comp = LocalFMU("f1.ctrl", fmu_dir / "FollowerController.fmu")
    lay = layout_for(comp.variables, 0x100)
    node = CanNode(HostedComponent("f1.ctrl", comp), lay, _Bus())
    try:
        reset = can.Message(arbitration_id=lay.control_id, data=control_frame(RESET, 0, 0, 0.0), is_extended_id=False)
        node.handle(reset)
        first = list(node.bus.sent)
        node.bus.sent.clear()
        node.handle(reset)
        assert node.bus.sent == first and node.counters.duplicate == 1
        # STATUS: ok, counter 0, step 0, the CRC-8 of the CONTROL acted on and of the answer
        # (no input frame came: the node's are zeros)
        assert first[-1][1] == status_frame(0, 0, 0, [bytes(8)] * lay.in_frames() + [bytes(reset.data)],
                                            [d for _, d in first[:-1]])
        node.bus.sent.clear()
        node.handle(can.Message(arbitration_id=lay.control_id, data=control_frame(RESET, 7, 0, 0.0),
                                is_extended_id=False))
        assert node.bus.sent == [] and node.counters.foreign == 1
    finally:
        node.host.terminate()


class _Bus:
    """What a node sends, kept (a unit test of the node's answers, no bus behind it)."""

    def __init__(self):
        self.sent = []

    def send(self, msg):
        self.sent.append((msg.arbitration_id, bytes(msg.data)))


def test_a_node_that_boots_late_is_waited_for_and_the_recording_replays(fmu_dir, tmp_path):
    """The node comes up 1.5 s after the master (a thread on a virtual bus): RESET goes out
    again until it answers; the recording of that run, with the repeats in it, replays as the
    run bit for bit, every frame the master sends compared, the repeats skipped."""
    import threading

    import numpy as np

    from orchestrator.run.runner import run_scenario
    from tests.bridges.test_can import can_spec, channel, covert2, serve_f1_ctrl

    chan, log, box = channel(), tmp_path / "late.log", {}
    starter = threading.Timer(1.5, lambda: box.update(server=serve_f1_ctrl(fmu_dir, "virtual", chan, 1.0)[0]))
    starter.start()
    try:
        live = run_scenario(covert2(1.0, can_spec(chan, record=str(log), start_timeout=30.0)), tmp_path / "live",
                            fmu_dir, make_figures=False)
    finally:
        starter.join()
        box["server"].close()
    st = live.result.stats["remote"]["f1.ctrl"]
    assert live.result.error is None and st["resent"] >= 2 and st["stale"] == 0, st
    again = run_scenario(covert2(1.0, can_spec(channel(), replay=str(log))), tmp_path / "again", fmu_dir,
                         make_figures=False)
    assert np.array_equal(again.result.data, live.result.data)
    rs = again.result.stats["remote"]["f1.ctrl"]
    assert rs["mismatched_tx"] == 0 and rs["skipped_repeats"] > 0, rs
