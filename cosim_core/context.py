"""What a process of this project keeps from one run to the next, in one explicit object.

The core reads model descriptions once per file version, extracts each FMU and SSP once,
reads the transports' entry points once and hands FMI callback structures to the instances
it creates. All of it lives in :data:`CONTEXT`, not in module globals, so that what a
campaign worker inherits from its previous task is written down in one place, and a test or
a worker can start afresh with :func:`reset`. The folders it extracted are removed when the
process exits (a process killed with SIGKILL leaves them for the next process to sweep:
:func:`~.safezip.sweep_stale`).

A transport that keeps state of its own (a pool of sessions, say) keeps it itself: the core
knows no transport.
"""

from __future__ import annotations

import atexit
import shutil
from dataclasses import dataclass, field


@dataclass
class Context:
    """The process's caches and the files and structures it owns."""

    # FMI callback structures of the live instances: an instance may call its logger until it
    # is freed, also after its component was collected; released once freeInstance returned
    callbacks: list = field(default_factory=list)
    described: dict = field(default_factory=dict)  # (resolved path, size, mtime) -> (description, variables)
    extracted: dict = field(default_factory=dict)  # FMU file (resolved) -> its extraction folder
    ssp_dirs: list = field(default_factory=list)  # extraction folders of SSP packages
    entry_points: dict | None = None  # transport name -> entry point (read once, not loaded)
    loaded: dict = field(default_factory=dict)  # transport name -> Transport, or None if it did not load
    missing: dict = field(default_factory=dict)  # transport name -> (missing module, "pip install ..." hint)
    swept: bool = False  # the stale folders of dead processes removed (once per process)

    def folders(self) -> list:
        return [*self.extracted.values(), *self.ssp_dirs]


CONTEXT = Context()


def reset(remove_files: bool = True) -> None:
    """Start afresh: the caches dropped, the entry points read again on next use, and (with
    ``remove_files``) the extraction folders removed. The callback structures of instances
    still alive are kept: they are released when their instances are freed."""
    if remove_files:
        _remove(CONTEXT.folders())
        CONTEXT.extracted.clear()
        CONTEXT.ssp_dirs.clear()
    CONTEXT.described.clear()
    CONTEXT.entry_points = None
    CONTEXT.loaded.clear()
    CONTEXT.missing.clear()


def _remove(folders) -> None:
    for d in folders:
        shutil.rmtree(d, ignore_errors=True)


@atexit.register
def _at_exit():
    _remove(CONTEXT.folders())
