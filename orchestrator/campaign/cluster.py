"""The Dask cluster a campaign runs on: an existing scheduler (its address or its file), or a
local cluster of worker processes that leave the co-simulation the GIL."""

from __future__ import annotations

import logging
import signal
from pathlib import Path

from cosim_core.errors import FormationError

CONNECT_TIMEOUT = 10.0  # [s] an existing scheduler must answer within


# A worker's event loop wakes up for its profiler (every 10 ms, it samples every thread's
# stack), its latency tick (20 ms) and its memory monitor (100 ms), each time taking the GIL
# from the co-simulation: measured, the profiler alone made each run's stepping 15 % slower on
# 2 workers. The local cluster's workers run without the profiler and wake up once a second.
QUIET_WORKERS = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s",
                 "distributed.admin.tick.limit": "60s", "distributed.worker.memory.monitor-interval": "1s"}


def connect(workers: int, scheduler: str | None, scheduler_file: str | None = None,
            timeout: float = CONNECT_TIMEOUT):
    """A client of the scheduler at ``scheduler`` (or written in ``scheduler_file``, as
    ``dask scheduler --scheduler-file`` writes it), or of a local cluster of ``workers``
    processes; one that does not answer within ``timeout`` is one line (FormationError)."""
    from distributed import Client, LocalCluster

    for name in ("distributed", "distributed.scheduler", "distributed.core", "distributed.comm"):
        logging.getLogger(name).setLevel(logging.CRITICAL if scheduler or scheduler_file else logging.WARNING)
    logging.getLogger("distributed.nanny").setLevel(logging.ERROR)  # "still alive ... killing" at close
    if scheduler or scheduler_file:
        where = f"--scheduler {scheduler}" if scheduler else f"--scheduler-file {scheduler_file}"
        if scheduler_file and not Path(scheduler_file).is_file():
            raise FormationError(f"{where}: no such file (dask scheduler --scheduler-file writes it)")
        try:
            client = Client(scheduler, scheduler_file=scheduler_file, timeout=f"{timeout}s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise FormationError(f"{where}: no Dask scheduler answered within {timeout:g} s "
                                 f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else 'no answer'})"
                                 ) from None
        return client, None
    cluster = _local_cluster(LocalCluster, workers)
    try:
        return Client(cluster), cluster
    except BaseException:
        cluster.close()
        raise


def _local_cluster(make, workers: int):
    """A local cluster whose worker processes never see Ctrl-C. A terminal sends SIGINT to its
    whole process group, the workers too: each then printed its tracebacks (KeyboardInterrupt,
    CancelledError) before the command had stopped them. The cluster's thread is started with
    SIGINT blocked, and so is every worker process it starts (a blocked signal stays blocked
    across fork and exec), restarted ones too; the command's own thread gets it back after, and
    a Ctrl-C meanwhile is acted on then. (multiprocessing's resource tracker, which the first
    worker process starts, unblocks SIGINT in the thread that starts it: it is started here,
    before.)"""
    from multiprocessing import resource_tracker

    import dask

    resource_tracker.ensure_running()
    mask = getattr(signal, "pthread_sigmask", lambda how, signals: set())  # POSIX
    old = mask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        with dask.config.set(QUIET_WORKERS):
            cluster = make(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                           silence_logs=logging.ERROR)
    except BaseException:
        mask(signal.SIG_SETMASK, old)
        raise
    try:
        mask(signal.SIG_SETMASK, old)  # a Ctrl-C of the start is raised here
        return cluster
    except BaseException:
        cluster.close()
        raise
