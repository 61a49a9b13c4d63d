"""Checks of the values users give (scenarios, SSP annotations, CLI): types, bounds, names.

Every check names where the value came from (file and element) and what was expected, and
raises the given error class (a :class:`~cosim_core.errors.FormationError`); values from SSP
annotations arrive as strings and are converted here.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import field
from pathlib import Path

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


def real(lo: float, hi: float, lo_open: bool = False, allow_inf: bool = False):
    """A field check: a number (not a string: the numbers of a TOML file) in [lo, hi]."""
    def check(v, where, err=ScenarioError):
        if isinstance(v, str):
            raise err(f"{where}: expected a number, got str {v!r}")
        return number(v, where, lo, hi, lo_open=lo_open, allow_inf=allow_inf, err=err)
    return check


def whole(lo: int, hi: int):
    """A field check: an integer (not a string, not a bool) in [lo, hi]."""
    def check(v, where, err=ScenarioError):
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


# -- paths named in the user's files (docs/reference/scenario-files.md, "Files") ----------------
# The rule, once: a file a run WRITES is named relative to the run's output folder and stays
# inside it (no absolute path, no '..' out of it, no symlink out of it); a file a run READS is
# named relative to the folder of the file that names it (a scenario, a system file) and stays
# inside that folder (or another folder the user allowed). A transport's option that is a path
# says which with its check: ``checks.opt(None, checks.read_path)`` or ``checks.written_path``.
def read_path(v, where, err):
    """A field check: a file the run reads (where it may be: :func:`read_inside`)."""
    return text(v, where, err)


def written_path(v, where, err):
    """A field check: a file the run writes (where it may be: :func:`written_inside`)."""
    return text(v, where, err)


PATH_CHECKS = {read_path: "read", written_path: "write"}


def path_fields(cls) -> dict:
    """{field: "read" or "write"} of the options dataclass ``cls``: its fields that are paths; a
    table of keyword arguments whose check has ``paths`` ({key: "read" or "write"}): that."""
    import dataclasses

    out = {}
    for f in dataclasses.fields(cls):
        check = f.metadata.get("check")
        kind = PATH_CHECKS.get(check) or getattr(check, "paths", None)
        if kind:
            out[f.name] = kind
    return out


def read_inside(value, base, where, err=ScenarioError, roots=()) -> Path:
    """The file ``value`` names, relative to ``base`` (the folder of the file naming it), if it is
    inside ``base`` or one of ``roots`` with its symlinks followed; else ``err``."""
    p = Path(text(value, where, err))
    full = Path(os.path.abspath(p if p.is_absolute() else Path(base) / p))
    allowed = [Path(os.path.realpath(r)) for r in (base, *roots)]
    if not any(Path(os.path.realpath(full)).is_relative_to(r) for r in allowed):
        link = " (through a symbolic link)" if any(full.is_relative_to(os.path.abspath(r)) for r in (base, *roots)) \
            else ""
        raise err(f"{where}: {value!r} is outside {Path(base).resolve()}{link}, the folder of the file that names it: "
                  f"a file a run reads must be in that folder{' or in ' + ', '.join(map(str, roots)) if roots else ''}")
    return full


def written_inside(value, folder, where, err=ScenarioError, shown=None) -> Path:
    """The file ``value`` names inside ``folder`` (the run's output folder; None: not known yet,
    the name alone is checked, and returned normalized), its symlinks followed; else ``err``.
    ``shown``: the folder's name in the message (the staging folder is never named)."""
    p = Path(text(value, where, err))
    shown = shown or folder or "the run's output folder"
    if p.is_absolute():
        raise err(f"{where}: {value!r} is an absolute path: a file a run writes is named relative to its output "
                  f"folder and stays inside it (e.g. {p.name!r})")
    rel = Path(os.path.normpath(p))
    if not rel.parts or rel.parts[0] == "..":
        raise err(f"{where}: {value!r} leads out of {shown}: a file a run writes stays inside its output folder")
    if folder is None:
        return rel
    root = Path(os.path.realpath(folder))
    full = Path(os.path.realpath(root / rel))
    if full == root or not full.is_relative_to(root):
        raise err(f"{where}: {value!r} leads out of {shown} (through a symbolic link): a file a run writes stays "
                  f"inside its output folder")
    return Path(os.path.abspath(folder)) / rel
