"""A Ctrl-C that lands while a finished run's metadata and summary are written waits until
they are on disk, then stops the command (the figures are skipped)."""

import json
import os
import signal

import pytest

from cosim_core.errors import RunInterrupted
from orchestrator.model.scenario import load_scenario, resolve
from orchestrator.run import runner

pytestmark = pytest.mark.robust


def test_sigint_while_summarizing_keeps_the_summary(fmu_dir, tmp_path, monkeypatch):
    from dataclasses import replace

    from orchestrator.run import profile

    real = profile.FORMATION.summarize

    def summarize_then_signal(res, system, sc):
        os.kill(os.getpid(), signal.SIGINT)  # a real signal, in the middle of writing the records
        return real(res, system, sc)

    monkeypatch.setattr(profile, "FORMATION", replace(profile.FORMATION, summarize=summarize_then_signal))
    sc = load_scenario(resolve("paper2_covert2")).replace(run={"stop": 2.0})
    with pytest.raises(RunInterrupted) as info:
        runner.run_scenario(sc, tmp_path / "r", fmu_dir)
    assert info.value.signum == signal.SIGINT and "results and summary written" in str(info.value)
    out = tmp_path / "r"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["simulated_until"] == 2.0 and summary["status"] == "ok"
    assert (out / "metadata.json").is_file() and (out / "results.csv").is_file()
    assert not (out / "figures").exists()  # stopped before drawing
