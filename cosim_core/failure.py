"""The line a slave of this project logs when one of its calls fails, and its reader: one
format for both sides. The module is bundled into every FMU (fmus/build.py); it imports only
the standard library.

    <Model> instance '<name>' failed in <call> at t=<t>: <Error>: <message>

followed by the traceback on the next lines.
"""

from __future__ import annotations

import re

_LINE = re.compile(r"(?P<model>\S+) instance '(?P<instance>.*)' failed in (?P<call>.+?) at t=(?P<t>\S+): "
                   r"(?P<error>[\w.]+)(?:: (?P<message>.*))?")


def failure_line(model: str, instance: str, call: str, t: float, exc: BaseException) -> str:
    """The first line of a failure of ``call`` at ``t``."""
    return f"{model} instance '{instance}' failed in {call} at t={t:.6g}: {type(exc).__name__}: {exc}"


def parse_failure(text: str) -> dict | None:
    """The fields of a failure line (the first line of ``text``), or None if it is none:
    model, instance, call, t, error (the exception's type name) and message."""
    lines = text.strip().splitlines()
    m = _LINE.fullmatch(lines[0]) if lines else None
    return m.groupdict() if m else None
