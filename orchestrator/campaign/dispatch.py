"""How a campaign's runs go to the workers: several runs per task when runs are short, and
the progress line.

A Dask task costs the scheduler's round trip, the transfer of its result and the worker's
event loop beside the run, whatever the run's length. A task of runs that take tens of
milliseconds each is mostly that cost; a batch of such runs per task pays it once. The batch
size comes from the runs measured so far: as many runs as fill :data:`TASK_TARGET_S`, at
most :data:`MAX_BATCH`, and never more than the runs left over twice the workers, so that at
the end no worker waits idle while another still has a long batch. The first
tasks hold one run each: until a run has been measured nothing is known. A batch's results
come back together: the runs of a batch its worker did not finish (the worker died) are
retried with it, so a batch is kept short (a few seconds of work is lost at most).
"""

from __future__ import annotations

import statistics
import sys
import time

TASK_TARGET_S = 2.0  # a task this long pays its scheduling and transfer (tens of ms) about once per 2 s
MAX_BATCH = 32
IN_FLIGHT_PER_WORKER = 4  # tasks queued per worker: none waits for the scheduler between two tasks


class BatchSizer:
    """Runs per task from the measured seconds of the runs so far (their median, so that a
    slow run does not shrink every batch after it). One sizer serves a whole campaign: the
    calibration runs measure the scored runs' first batches."""

    def __init__(self, workers: int):
        self.workers = max(1, workers)
        self.seconds: list = []

    def observe(self, run_seconds) -> None:
        self.seconds.extend(run_seconds)
        del self.seconds[:-64]  # the recent runs: a campaign's later runs may be longer

    def size(self, remaining: int) -> int:
        if not self.seconds or remaining <= 0:
            return 1
        per_run = max(statistics.median(self.seconds), 1e-6)
        share = remaining // (2 * self.workers)  # the end: no worker idle long while another finishes
        return max(1, min(MAX_BATCH, int(TASK_TARGET_S / per_run + 1e-9), share))  # 2.0 // 0.1 is 19.0


class Progress:
    """count, rate and time left on stderr: one updating line on a terminal, else a line every
    ``every`` seconds. ``work`` (total, done): the runs' simulated seconds, by which the time
    left is estimated (a campaign's calibration runs are 19 times longer than its scored runs:
    counted in runs, the estimate swung from 594 to 329 minutes while they ran)."""

    def __init__(self, total: int, done: int, stream=None, every: float = 10.0, work: tuple | None = None):
        self.total, self.done, self.new, self.t0 = total, done, 0, time.monotonic()
        self.work_total, self.work_done = work if work is not None else (None, 0.0)
        self.work_new = 0.0
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.every, self.last = every, 0.0

    @classmethod
    def of_runs(cls, runs, todo, stop: float) -> Progress:
        """Over ``runs`` (dicts with their ``stop``, else ``stop``), ``todo`` of them still to run."""
        seconds = sum(float(r.get("stop", stop)) for r in runs)
        left = sum(float(r.get("stop", stop)) for r in todo)
        return cls(len(runs), len(runs) - len(todo), work=(seconds, seconds - left))

    def update(self, n: int = 1, final: bool = False, work: float = 0.0, first: bool = False):
        self.done += n
        self.new += n
        self.work_done += work
        self.work_new += work
        now = time.monotonic()
        if not (final or first) and not self.tty and now - self.last < self.every:
            return
        self.last = now
        elapsed = max(now - self.t0, 1e-9)
        rate = self.new / elapsed
        if self.work_total is not None:  # by simulated time: long and short runs weigh what they cost
            speed = self.work_new / elapsed
            left = (self.work_total - self.work_done) / speed if speed > 0 else float("inf")
        else:
            left = (self.total - self.done) / rate if rate > 0 else float("inf")
        eta = "?" if left == float("inf") else f"{int(left // 60)}:{int(left % 60):02d}"
        width = 30
        bar = "#" * int(width * self.done / max(self.total, 1))
        line = f"[{bar:<{width}}] {self.done}/{self.total} runs, {rate:.2f} runs/s, {eta} left"
        self.stream.write(("\r" + line + ("\n" if final else "")) if self.tty else line + "\n")
        self.stream.flush()
