"""Ctrl-C and SIGTERM, handled between steps, never inside a component call.

Python raises KeyboardInterrupt wherever the main thread happens to be when SIGINT arrives:
inside an FMU's Python code that is inside pythonfmu's C++ (which frees the instance when an
exception reaches it), inside fmpy's ctypes call, inside a half-written file. While a run is
guarded (:func:`guard`), SIGINT and SIGTERM only record which signal came; the master looks at
:func:`pending` once per communication step, stops there with
:class:`~cosim_core.errors.RunInterrupted` and everything computed so far is kept. Outside a
guarded section the handler raises ``RunInterrupted`` at once. Exit status: 128 + signal
(130 for Ctrl-C, 143 for SIGTERM).
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

from .errors import RunInterrupted

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_NAMES = {signal.SIGINT: "Ctrl-C (SIGINT)", signal.SIGTERM: "SIGTERM"}
_state = {"depth": 0, "signum": None}


def describe(signum: int) -> str:
    return _NAMES.get(signum, f"signal {signum}")


def _handler(signum, frame):
    _state["signum"] = signum
    if _state["depth"] == 0:
        raise RunInterrupted(f"stopped by {describe(signum)}", signum)


def install() -> None:
    """Route SIGINT and SIGTERM through this module for the life of the process (the CLI)."""
    for s in SIGNALS:
        signal.signal(s, _handler)


def pending() -> int | None:
    """The signal received since the guarded section began, if any."""
    return _state["signum"]


def exit_status(exc: BaseException) -> int:
    return 128 + int(getattr(exc, "signum", signal.SIGINT))


@contextmanager
def guard():
    """Defer SIGINT/SIGTERM to :func:`pending` (main thread only; elsewhere a no-op, since
    Python delivers signals to the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in SIGNALS}
    for s in SIGNALS:
        signal.signal(s, _handler)
    _state["depth"] += 1
    if _state["depth"] == 1:
        _state["signum"] = None
    try:
        yield
    finally:
        _state["depth"] -= 1
        if _state["depth"] == 0:
            for s, h in previous.items():
                signal.signal(s, h if h is not None else signal.SIG_DFL)
