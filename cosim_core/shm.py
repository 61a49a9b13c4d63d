"""Shared memory between the worker processes of a partitioned run (:mod:`.partition`): the
output values of every component, and a spinning barrier."""

from __future__ import annotations

import platform
import threading
import time as _time

# x86 (TSO): a store is never made visible before an earlier store, nor a load performed before
# an earlier load. A worker that sees another's arrival count incremented therefore sees every
# value that worker wrote before incrementing it: the barrier needs no lock. On other machines
# (ARM, POWER: weaker orders) a lock's release and acquire order them.
ORDERED_STORES = platform.machine().lower() in ("x86_64", "amd64", "i386", "i686", "x86")


class SpinBarrier:
    """A barrier for worker processes on separate cores: each arrival is an increment of the
    worker's own counter (under a lock where the machine does not keep stores in order:
    :data:`ORDERED_STORES`), waiting is spinning on the others' counters, yielding the core
    after a while (more workers than cores). ``abort()`` breaks it for every waiter."""

    SPINS = 20000

    def __init__(self, ctx, parties, ordered: bool = ORDERED_STORES):
        self.parties, self.ordered = parties, ordered
        self.counts = ctx.RawArray("q", parties + 1)  # the last slot: aborted
        self.lock = ctx.Lock()
        self.me = None
        self.n = 0

    def wait(self):
        counts, me, ordered = self.counts, self.me, self.ordered
        self.n += 1
        n = self.n
        if ordered:
            counts[me] = n  # its only writer: the values it wrote before are visible first
        else:
            with self.lock:
                counts[me] = n
        spins, aborted = 0, self.parties
        for i in range(self.parties):
            if i == me:
                continue
            while counts[i] < n:
                if counts[aborted]:
                    raise threading.BrokenBarrierError
                spins += 1
                if spins > self.SPINS:
                    _time.sleep(0)
        if not ordered:
            with self.lock:  # acquire: the values written before the others' arrival are visible
                pass
        if counts[aborted]:
            raise threading.BrokenBarrierError

    def abort(self):
        with self.lock:
            self.counts[self.parties] = 1


class Shared:
    """Output values of every component in two buffers (communication point k: k mod 2), at
    their positions in the value buffer (:mod:`.schedule`): slices of the shared ctypes array
    (for the few values of a call, cheaper than numpy's conversion of a list)."""

    def __init__(self, size, array):
        self.size = size  # the outputs of a schedule's value buffer (its positions are theirs here)
        self.width = max(size, 1)
        self.arr = array  # RawArray("d", 2 * width)

    def put(self, r, start, values):
        o = (r % 2) * self.width + start
        self.arr[o:o + len(values)] = values

    def get(self, r, start, stop):
        o = (r % 2) * self.width
        return self.arr[o + start:o + stop]
