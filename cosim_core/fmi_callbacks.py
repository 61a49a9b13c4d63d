"""The FMI callback structures handed to FMU instances (cosim_core.component)."""

from __future__ import annotations

import ctypes
import itertools
import logging
import weakref

from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackLoggerTYPE

logger = logging.getLogger("cosim_core.component")


_MEMORY: list = []


def _memory_callbacks():
    """calloc/free for every instance: one pair for the process (not a libc handle per instance)."""
    if not _MEMORY:
        libc = ctypes.CDLL(None)
        libc.calloc.restype = ctypes.c_void_p
        _MEMORY.extend([fmi2CallbackAllocateMemoryTYPE(lambda n, s: libc.calloc(n, s)),
                        fmi2CallbackFreeMemoryTYPE(lambda p: libc.free(ctypes.c_void_p(p)))])
    return _MEMORY[0], _MEMORY[1]


# fmpy's logger proxy (addLoggerProxy, which formats printf-style messages in C) keeps ONE
# logger for the process (a C static): the last one registered receives the messages of every
# instance. So every instance gets the same logger, and its componentEnvironment says whose
# message it is (a key into _ROUTES, weak: a run's components are freed with the run).
_ROUTES: dict = {}
_KEYS = itertools.count(1)


def route(component) -> int:
    """The componentEnvironment of ``component``'s FMU instance: its messages reach its
    ``_logger`` (no other component's)."""
    key = next(_KEYS)
    _ROUTES[key] = weakref.ref(component, lambda _, k=key: _ROUTES.pop(k, None))
    return key


def _dispatch(env, instance, status, category, message):
    ref = _ROUTES.get(env or 0)
    comp = ref() if ref is not None else None
    if comp is not None:
        comp._logger(env, instance, status, category, message)
    elif status >= 3:
        logger.debug("a freed FMU instance logged: %s", message.decode("utf-8", "replace") if message else "")


LOGGER = fmi2CallbackLoggerTYPE(_dispatch)


