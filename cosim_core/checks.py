"""Checks of the values users give (scenarios, SSP annotations, CLI): types, bounds, names.

Every check names where the value came from (file and element) and what was expected, and
raises the given error class (a :class:`~cosim_core.errors.FormationError`); values from SSP
annotations arrive as strings and are converted here.
"""

from __future__ import annotations

import math
import re
from dataclasses import field

from .errors import ScenarioError

SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,99}$")
MAX_STEPS = 50_000_000  # communication steps of one run
MIN_STEP = 1e-6  # [s]


def safe_name(value, where, err=ScenarioError) -> str:
    """A name usable as one file-name component (letters, digits, _ . + -; no path)."""
    if not isinstance(value, str) or not SAFE_NAME.match(value) or value in (".", ".."):
        raise err(f"{where}: {value!r} is not a safe name (letters, digits, '_', '.', '+', '-'; at most 100 "
                  f"characters; no '/' or '..')")
    return value


def number(value, where, lo=-math.inf, hi=math.inf, lo_open=False, allow_inf=False, err=ScenarioError) -> float:
    """A finite float (inf only with ``allow_inf``) in [lo, hi] (lo excluded with ``lo_open``);
    strings are parsed (SSP annotations)."""
    if isinstance(value, str):
        try:
            value = float(value.strip())
        except ValueError:
            raise err(f"{where}: expected a number, got {value!r}") from None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise err(f"{where}: expected a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if math.isnan(value) or (math.isinf(value) and not (allow_inf and value > 0)):
        raise err(f"{where}: expected a finite number, got {value}")
    if value < lo or (lo_open and value == lo) or value > hi:
        lo_s = "-inf" if lo == -math.inf else f"{lo:g}"
        hi_s = "inf" if hi == math.inf else f"{hi:g}"
        raise err(f"{where}: {value:g} is outside {'(' if lo_open else '['}{lo_s}, {hi_s}]")
    return value


def integer(value, where, lo, hi, err=ScenarioError) -> int:
    """An int in [lo, hi]; strings in any base Python reads (``0x100``) are parsed."""
    if isinstance(value, str):
        try:
            value = int(value.strip(), 0)
        except ValueError:
            raise err(f"{where}: expected an integer, got {value!r}") from None
    if isinstance(value, bool) or not isinstance(value, int):
        raise err(f"{where}: expected an integer, got {type(value).__name__} {value!r}")
    if not lo <= value <= hi:
        raise err(f"{where}: {value} is outside [{lo}, {hi}]")
    return value


def choice(value, where, options, err=ScenarioError) -> str:
    if not isinstance(value, str) or value not in options:
        raise err(f"{where}: expected one of {', '.join(map(repr, options))}, got {value!r}")
    return value


def text(value, where, err=ScenarioError) -> str:
    if not isinstance(value, str) or not value or "\0" in value:
        raise err(f"{where}: expected a non-empty string, got {value!r}")
    return value


# -- option fields of the transports' typed options (cosim_core.transports) ---------------
def opt(default, check):
    """A field of a frozen options dataclass, checked by ``check(value, where, err)`` on load."""
    return field(default=default, metadata={"check": check})


def positive(hi: float):
    return lambda v, where, err: number(v, where, 0.0, hi, lo_open=True, err=err)


def one_of(*options):
    return lambda v, where, err: choice(v, where, options, err)


def text_value(v, where, err):
    return text(v, where, err)


def name_value(v, where, err):
    return safe_name(v, where, err)


def typed_table(cls, table, where: str, err=ScenarioError, what: str = ""):
    """An instance of the frozen dataclass ``cls`` from a table: every key a field (else the
    closest field is suggested), every value through its field's ``check``."""
    import dataclasses

    if not isinstance(table, dict):
        raise err(f"{where}: must be a table, got {type(table).__name__} {table!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values = {}
    for key, value in table.items():
        if key not in fields:
            raise err(f"{where} unknown key '{key}'{what}{did_you_mean(key, fields)}")
        check = fields[key].metadata.get("check")
        values[key] = check(value, f"{where} {key}", err) if check else value
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise err(f"{where}: {exc}") from None


def real(lo: float, hi: float, lo_open: bool = False):
    """A field check: a number (not a string) in [lo, hi]."""
    def check(v, where, err):
        if isinstance(v, str):
            raise err(f"{where}: expected a number, got str {v!r}")
        return number(v, where, lo, hi, lo_open=lo_open, err=err)
    return check


def whole(lo: int, hi: int):
    """A field check: an integer (not a string, not a bool) in [lo, hi]."""
    def check(v, where, err):
        if isinstance(v, str):
            raise err(f"{where}: expected an integer, got str {v!r}")
        return integer(v, where, lo, hi, err)
    return check


def flag(v, where, err):
    if not isinstance(v, bool):
        raise err(f"{where}: expected true or false, got {type(v).__name__} {v!r}")
    return v


def did_you_mean(key: str, known, what: str = "known") -> str:
    """`` (did you mean 'x'?)`` for the closest of ``known``, else `` (known: a, b, ...)``."""
    import difflib

    close = difflib.get_close_matches(key, list(known), n=1)
    return f" (did you mean '{close[0]}'?)" if close else f" ({what}: {', '.join(sorted(known))})"
