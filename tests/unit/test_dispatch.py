"""Batch sizes of a campaign's tasks (orchestrator.campaign.dispatch), against sizes worked out
by hand from the rule: as many runs as fill the target, at most the cap, at most the runs
left over twice the workers, at least one."""

import pytest

from orchestrator.campaign import dispatch
from orchestrator.campaign.dispatch import BatchSizer


def test_nothing_measured_is_one_run_per_task():
    assert BatchSizer(2).size(1000) == 1


@pytest.mark.parametrize("seconds, remaining, workers, expected", [
    ([0.1] * 5, 1000, 2, 20),  # 2.0 s / 0.1 s
    ([0.1] * 5, 40, 2, 10),  # 40 left over 2 x 2 workers
    ([0.01] * 5, 10_000, 2, 32),  # the cap
    ([3.0] * 5, 1000, 2, 1),  # runs longer than the target: one each
    ([0.5, 0.5, 0.5, 9.0, 9.0], 1000, 2, 4),  # the median (0.5 s), not the mean (3.9 s)
    ([0.1] * 5, 3, 2, 1),  # the end of the campaign
    ([0.1] * 5, 0, 2, 1),
])
def test_the_batch_size_follows_the_measured_runs(seconds, remaining, workers, expected):
    s = BatchSizer(workers)
    s.observe(seconds)
    assert s.size(remaining) == expected


def test_only_the_recent_runs_count_and_the_module_settings_are_read_when_sizing(monkeypatch):
    s = BatchSizer(1)
    s.observe([0.01] * 100)
    s.observe([1.0] * 64)  # the campaign's runs got longer: the old ones are forgotten
    assert s.size(1000) == 2
    monkeypatch.setattr(dispatch, "TASK_TARGET_S", 10.0)
    assert s.size(1000) == 10
