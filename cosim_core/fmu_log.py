"""What an FMU logs, read as the outcome of the call that logged it: the messages and errors
of a :class:`~.component.LocalFMU`, an interrupt its Python code caught raised again in the
host, and a failure turned into a ComponentError that names the component and the time."""

from __future__ import annotations

import logging

from .errors import ComponentError
from .failure import parse_failure

logger = logging.getLogger("cosim_core.component")


class FMULog:
    """The log handling of an FMU instance (``name``, ``t``, ``messages``, ``errors``)."""

    def _logger(self, env, instance, status, category, message):
        # fmpy's native proxy (addLoggerProxy) has formatted the printf-style message already
        text = message.decode("utf-8", "replace") if message else ""
        self.messages.append(text)
        del self.messages[:-50]
        if status >= 3:  # fmi2Error, fmi2Fatal: the detail of the failure the call reports
            self.errors.append(text)
            del self.errors[:-20]
            self._logged.value = 1  # the C loop (fastloop.c) looks at it after each call
            logger.debug("%s: %s", self.name, text)

    def _interrupt_in_log(self):
        """An interrupt the FMU's Python code caught (it may not cross into pythonfmu) is raised
        again here, in the host, as the interrupt it was."""
        for text in self.errors:
            failure = parse_failure(text)
            for exc in (KeyboardInterrupt, SystemExit):
                if failure and failure["error"] == exc.__name__:
                    self.errors.clear()
                    raise exc()

    def _check(self, what: str):
        self._interrupt_in_log()
        if self.errors:
            detail = self.errors[-1].strip()
            self.errors.clear()
            raise ComponentError(self.name, self.t, f"{what}: {detail.splitlines()[0] if detail else 'error'}",
                                 detail)

    def _fail(self, what: str, exc: Exception):
        # the FMU's own last message names instance, time and Python error on its first line;
        # the traceback that follows goes to the log and the exception's ``detail``
        self._interrupt_in_log()
        ours = [m for m in self.errors or self.messages if parse_failure(m)]
        detail = (ours or self.errors or self.messages or [str(exc)])[-1].strip() or str(exc)
        logger.debug("%s: %s failed:\n%s", self.name, what, detail)
        raise ComponentError(self.name, self.t, f"{what}: {detail.splitlines()[0]}", detail) from exc

    def _slave_failed(self) -> bool:
        """The status decides (FMI 2.0): a call that returned fmi2OK/fmi2Warning succeeded, even
        if the FMU logged an error-level line. One exception: this project's slaves, which can
        only return a status from doStep (pythonfmu answers fmi2OK for every other call whose
        Python code returns), log their failures as "<Model> instance '<name>' failed in ...";
        such a line is the failure of the call that logged it."""
        if any(parse_failure(m) for m in self.errors):
            return True
        self.errors.clear()
        return False

    def _status(self, what: str, status: int):
        if status > 1 or (self.errors and self._slave_failed()):  # fmi2Discard, fmi2Error, fmi2Fatal
            self._check(what)
            raise ComponentError(self.name, self.t, f"{what} returned status {status}")
