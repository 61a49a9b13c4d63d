"""The partitioned run's barrier and shared buffer (cosim_core/shm.py) between real processes:
every value one worker published before a barrier is what the other reads after it, with the
lock-free barrier (x86) and the locked one; an abort breaks a waiting worker."""

import multiprocessing as mp
import threading

import pytest

from cosim_core.shm import ORDERED_STORES, Shared, SpinBarrier

ROUNDS = 3000
WIDTH = 8


def _side(me, barrier, array, errors):
    barrier.me = me
    shared = Shared(2 * WIDTH, array)
    other = 1 - me
    bad = 0
    for k in range(ROUNDS):
        shared.put(k, me * WIDTH, [float(k * 10 + me)] * WIDTH)  # this round's buffer, own slots
        barrier.wait()
        got = shared.get(k, other * WIDTH, (other + 1) * WIDTH)
        bad += got != [float(k * 10 + other)] * WIDTH
        barrier.wait()  # the other has read round k before round k + 2 reuses the buffer
    errors[me] = bad


@pytest.mark.parametrize("ordered", [True, False])
def test_what_one_worker_publishes_before_a_barrier_the_other_reads_after_it(ordered):
    if ordered and not ORDERED_STORES:
        pytest.skip("this machine does not keep stores in order: the barrier takes its lock")
    ctx = mp.get_context("spawn")
    barrier = SpinBarrier(ctx, 2, ordered=ordered)
    array = ctx.RawArray("d", 2 * 2 * WIDTH)
    errors = ctx.RawArray("q", 2)
    for i in range(2):
        errors[i] = -1
    procs = [ctx.Process(target=_side, args=(i, barrier, array, errors)) for i in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=120)
    assert [p.exitcode for p in procs] == [0, 0]
    assert list(errors) == [0, 0]  # every round's values seen, none of the round before


def _waits(barrier, out):
    barrier.me = 0
    try:
        barrier.wait()
        out[0] = 1
    except threading.BrokenBarrierError:
        out[0] = 2


def test_an_abort_breaks_a_waiting_worker():
    ctx = mp.get_context("spawn")
    barrier = SpinBarrier(ctx, 2)
    out = ctx.RawArray("q", 1)
    p = ctx.Process(target=_waits, args=(barrier, out))
    p.start()
    barrier.abort()
    p.join(timeout=60)
    assert p.exitcode == 0 and out[0] == 2
