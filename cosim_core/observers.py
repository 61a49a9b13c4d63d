"""Step observers of the master (after libcosim's algorithm/observer split): what watches a
run without being part of the co-simulation algorithm. The master calls, in this order:

- ``started(master)`` once, before the first communication point;
- ``communication_point(k, t, outs)`` at every communication point t_k = t0 + k h, after the
  direct-feedthrough outputs are resolved and before the step (``outs``: the value buffer of
  :mod:`.schedule`, ``outs[master.schedule.port(component, output)]`` one output's value);
  may raise a FormationError to stop;
- ``stepped(k, t)`` after the step from t_k;
- ``finished(error) -> dict | None`` once; what it returns goes into ``Result.stats``.
"""

from __future__ import annotations

import math
import time as _time

import numpy as np

from . import interrupt
from .errors import DivergenceError, ResultsError, RunInterrupted

FLUSH_ROWS = 100  # rows handed to the sink at a time


class Observer:
    """Base class: every hook does nothing."""

    def started(self, master) -> None:
        pass

    def communication_point(self, k: int, t: float, outs: list) -> None:
        pass

    def stepped(self, k: int, t: float) -> None:
        pass

    def finished(self, error) -> dict | None:
        return None


class StopOnSignal(Observer):
    """SIGINT/SIGTERM recorded by :mod:`.interrupt` stop the run at the communication point."""

    def communication_point(self, k, t, outs):
        signum = interrupt.pending()
        if signum is not None:
            raise RunInterrupted(f"run stopped by {interrupt.describe(signum)} at t={t:.6g} s", signum)


def nonfinite_origin(master, outs, owners) -> str | None:
    """Of ``owners`` (components with a non-finite value in a row, in column order), the first
    whose inputs all come from finite outputs: where the value arose, not a component that
    passed it on (an attacker forwarding a controller's torque). None if each has a
    non-finite input (a loop) or the master does not say how its components connect."""
    system, sched = getattr(master, "system", None), getattr(master, "schedule", None)
    if system is None or sched is None:
        return None
    for owner in dict.fromkeys(owners):
        inputs = []
        for c in system.connections:
            (sc, sv), dc = c.src, c.dst[0]
            if dc == owner and sv in sched.outputs.get(sc, ()):
                inputs.append(outs[sched.port(sc, sv)])
        if all(not isinstance(v, float) or math.isfinite(v) for v in inputs):
            return owner
    return None


class Recorder(Observer):
    """The recorded rows (every ``every`` communication points), checked for non-finite values
    (divergence), handed to ``sink.write(rows)`` as they come (every :data:`FLUSH_ROWS`)."""

    def __init__(self, every: int, sink=None, types=None):
        self.every, self.sink = every, sink
        self.rows: list = []
        self.flushed = 0
        self.types = types
        # String columns hold text: the finiteness check reads the others
        self.text = [j for j, ty in enumerate(types or ()) if ty == "String"]
        self.numeric = [j for j, ty in enumerate(types or ()) if ty != "String"]

    def started(self, master):
        self.row, self.columns = master.row, master.columns
        record = getattr(master, "record", None) or []
        self.owner = ["time"] + [c for c, _ in record] if len(record) + 1 == len(self.columns) else None
        self.master = master

    def communication_point(self, k, t, outs):
        if k % self.every:
            return
        self.sample(t, outs)

    def sample(self, t, outs):
        """Record the row at ``t`` (also off the recording grid: a run's last sample)."""
        row = self.row(t, outs)
        self.rows.append(row)
        total = sum(row) if not self.text else sum(row[j] for j in self.numeric)
        if not math.isfinite(total):
            j = next(j for j, x in enumerate(row) if j not in self.text and not math.isfinite(x))
            bad = self.columns[j]
            owners = [self.owner[i] if self.owner else self.columns[i].split(".")[0] for i, x in enumerate(row)
                      if i not in self.text and not math.isfinite(x)]
            owner = nonfinite_origin(self.master, outs, owners) or owners[0]
            if owner != owners[0]:
                bad = next(c for i, c in enumerate(self.columns) if i not in self.text and not math.isfinite(row[i])
                           and (self.owner[i] if self.owner else c.split(".")[0]) == owner)
            raise DivergenceError(owner, t, f"{bad} is not finite: the co-simulation diverged")
        if self.sink is not None and len(self.rows) - self.flushed >= FLUSH_ROWS:
            self.flush()

    def flush(self):
        try:
            self.sink.write(self.rows[self.flushed:])
        except OSError as exc:
            where = getattr(self.sink, "path", None)  # the staging file: named as the results folder's
            raise ResultsError(f"{f'{where}: ' if where else ''}results could not be written "
                               f"({exc.strerror or exc}); the run was stopped and earlier results were left as "
                               "they were") from None
        self.flushed = len(self.rows)

    def finished(self, error):
        if self.sink is not None and len(self.rows) > self.flushed:
            self.flush()  # a ResultsError here replaces the run's error (Master._finish)
        return None

    def data(self, n_columns: int) -> np.ndarray:
        """The rows as an array: float, or object when a String column is recorded."""
        dtype = object if self.text else float
        return np.array(self.rows, dtype=dtype) if self.rows else np.zeros((0, n_columns), dtype=dtype)


class RealTimePacer(Observer):
    """Each step paced to the wall clock times ``factor``; overruns and step jitter reported."""

    def __init__(self, step: float, factor: float):
        self.factor, self.pace = factor, step / factor
        self.starts: list = []
        self.overruns = 0

    def started(self, master):
        self.wall = _time.perf_counter()

    def stepped(self, k, t):
        target = self.wall + (k + 1) * self.pace
        now = _time.perf_counter()
        if now > target:
            self.overruns += 1
        else:
            if target - now > 0.002:
                _time.sleep(target - now - 0.001)
            while _time.perf_counter() < target:
                pass
        self.starts.append(_time.perf_counter())

    def finished(self, error):
        periods = np.diff(np.array(self.starts)) if len(self.starts) > 1 else np.zeros(1)
        jitter = np.abs(periods - self.pace)
        return {"realtime": {"factor": self.factor, "step_s": self.pace, "overruns": self.overruns,
                             "jitter_p50_s": float(np.percentile(jitter, 50)),
                             "jitter_p99_s": float(np.percentile(jitter, 99)),
                             "jitter_max_s": float(jitter.max())}}


class Progress(Observer):
    """Calls ``callback(k, n_steps)`` every 100 steps and once at the end."""

    def __init__(self, callback, n_steps: int):
        self.callback, self.n = callback, n_steps

    def started(self, master):
        self.master = master

    def stepped(self, k, t):
        if k % 100 == 0:
            self.callback(k, self.n)

    def finished(self, error):
        if not isinstance(error, ResultsError):  # where the run ended (a failure: its communication point)
            self.callback(self.n if error is None else self.master.k, self.n)
        return None
