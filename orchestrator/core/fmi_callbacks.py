"""The FMI callback structures handed to FMU instances (orchestrator.core.component)."""

from __future__ import annotations

import ctypes
import logging

from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE

logger = logging.getLogger("orchestrator.core.component")


# FMI callback structures handed to FMU instances: kept for the life of the process, since an
# instance (or the library it lives in) may call its logger after the Python side let go of it
_CALLBACKS: list = []


_MEMORY: list = []


def _memory_callbacks():
    """calloc/free for every instance: one pair for the process (not a libc handle per instance)."""
    if not _MEMORY:
        libc = ctypes.CDLL(None)
        libc.calloc.restype = ctypes.c_void_p
        _MEMORY.extend([fmi2CallbackAllocateMemoryTYPE(lambda n, s: libc.calloc(n, s)),
                        fmi2CallbackFreeMemoryTYPE(lambda p: libc.free(ctypes.c_void_p(p)))])
    return _MEMORY[0], _MEMORY[1]


def _weak_logger(ref):
    def log(env, instance, status, category, message):
        comp = ref()
        if comp is not None:
            comp._logger(env, instance, status, category, message)
        elif status >= 3:
            logger.debug("a freed FMU instance logged: %s", message.decode("utf-8", "replace") if message else "")
    return log


