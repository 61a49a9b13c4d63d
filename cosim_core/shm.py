"""Shared memory between the worker processes of a partitioned run (:mod:`.partition`): the
output values of every component, and a spinning barrier."""

from __future__ import annotations

import threading
import time as _time

import numpy as np


class SpinBarrier:
    """A barrier for worker processes on separate cores: each arrival is a counter increment
    under a lock (the lock's release and acquire order the shared values around it), waiting
    is spinning on the others' counters, yielding the core after a while (more workers than
    cores). ``abort()`` breaks it for every waiter."""

    SPINS = 20000

    def __init__(self, ctx, parties):
        self.parties = parties
        self.counts = ctx.RawArray("q", parties + 1)  # the last slot: aborted
        self.lock = ctx.Lock()
        self.me = None
        self.n = 0

    def wait(self):
        counts, me = self.counts, self.me
        self.n += 1
        with self.lock:
            counts[me] += 1
        n, others, spins = self.n, [i for i in range(self.parties) if i != me], 0
        for i in others:
            while counts[i] < n:
                if counts[self.parties]:
                    raise threading.BrokenBarrierError
                spins += 1
                if spins > self.SPINS:
                    _time.sleep(0)
        with self.lock:  # acquire: the values written before the others' arrival are visible
            if counts[self.parties]:
                raise threading.BrokenBarrierError

    def abort(self):
        with self.lock:
            self.counts[self.parties] = 1


class Shared:
    """Output values of every component in two buffers (communication point k: k mod 2), at
    their positions in the value buffer (:mod:`.schedule`)."""

    def __init__(self, size, array):
        self.size = size  # the outputs of a schedule's value buffer (its positions are theirs here)
        self.buf = np.frombuffer(array, dtype=np.float64).reshape(2, max(size, 1))

    def put(self, r, start, values):
        self.buf[r % 2, start:start + len(values)] = values

    def get(self, r, start, stop):
        return self.buf[r % 2, start:stop].tolist()
