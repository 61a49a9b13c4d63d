"""Checks of the values users give (scenarios, SSP annotations, CLI): types, bounds, names.

Every check names where the value came from (file and element) and what was expected, and
raises the given error class (a :class:`~orchestrator.core.errors.FormationError`); values from SSP
annotations arrive as strings and are converted here.
"""

from __future__ import annotations

import math
import re
from dataclasses import field

from .errors import ScenarioError

SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,99}$")
ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/(.+)$")
MAX_STEPS = 50_000_000  # communication steps of one run
MIN_STEP = 1e-6  # [s]
MAX_ROBOTS = 500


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


def endpoints(value, where, err=ScenarioError) -> list[str]:
    """Zenoh endpoints ``proto/address`` (a list, or one string with commas)."""
    if isinstance(value, str):
        value = [s.strip() for s in value.split(",") if s.strip()]
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise err(f"{where}: expected a list of endpoints such as \"tcp/127.0.0.1:7447\", got {value!r}")
    for ep in value:
        m = ENDPOINT.match(ep)
        if not m:
            raise err(f"{where}: {ep!r} is not an endpoint (expected <tcp|udp|tls|quic|ws>/<host>:<port>)")
        if m.group(1) != "unixsock-stream":
            host, sep, port = m.group(2).split("#")[0].rpartition(":")
            if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
                raise err(f"{where}: {ep!r}: expected <host>:<port> with a port in 0..65535")
    return value


def is_loopback(endpoint: str) -> bool:
    m = ENDPOINT.match(endpoint)
    if not m:
        return False
    host = m.group(2).split("#")[0].rpartition(":")[0].strip("[]")
    return host in ("localhost", "::1") or host.startswith("127.")


# -- option fields of the transports' typed options (orchestrator.core.transports) ---------------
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


def endpoint_list(v, where, err):
    return tuple(endpoints(v, where, err))


def bus_kwargs(v, where, err):
    """Extra keyword arguments of ``can.Bus`` (``bus = { bitrate = 500000 }``, for the zenoh
    interface ``{ config = "master.json5" }``): names to numbers, text, flags or lists of them."""
    if not isinstance(v, dict):
        raise err(f"{where}: must be a table of python-can keyword arguments, got {type(v).__name__} {v!r}")
    scalar = (str, int, float, bool)
    for key, value in v.items():
        if not key.isidentifier() or key in ("interface", "channel"):
            raise err(f"{where}: {key!r} is not a python-can keyword argument here")
        if not (isinstance(value, scalar) or (isinstance(value, list) and all(isinstance(x, scalar) for x in value))):
            raise err(f"{where} {key}: expected a number, text, true/false or a list of them, got {value!r}")
    return tuple(sorted((k, tuple(x) if isinstance(x, list) else x) for k, x in v.items()))


def can_base_id(v, where, err):
    """A CAN id block start: a multiple of 0x80 in 0x000..0x780 (int or "0x100")."""
    value = integer(v, where, 0, 0x780, err)
    if value % 0x80:
        raise err(f"{where}: 0x{value:x} is not a multiple of 0x80")
    return value


def _id_pair(what: str, lo: int, hi: int):
    """A field check: two node ids (right, left) of one protocol, each lo..hi, different: a
    list or "a,b"."""
    def check(v, where, err):
        items = v.split(",") if isinstance(v, str) else v
        if not isinstance(items, list | tuple) or len(items) != 2:
            raise err(f"{where}: expected two {what} node ids (right, left), got {v!r}")
        ids = tuple(integer(x, where, lo, hi, err) for x in items)
        if ids[0] == ids[1]:
            raise err(f"{where}: the right and left wheel have the same {what} node id {ids[0]}")
        return ids
    return check


node_ids = _id_pair("ODrive", 0, 63)  # CANSimple: 6-bit node id (arbitration id = node << 5 | command)
canopen_node_ids = _id_pair("CANopen", 1, 127)  # CiA 301: 0 is the NMT broadcast address


def per_wheel(lo: float, hi: float):
    """A field check: a number in (lo, hi], or two of them (right, left wheel)."""
    def check(v, where, err):
        items = v if isinstance(v, list | tuple) else [v]
        if len(items) not in (1, 2) or any(isinstance(x, str | bool) for x in items):
            raise err(f"{where}: expected a number or two (right, left), got {v!r}")
        out = tuple(number(x, where, lo, hi, lo_open=True, allow_inf=True, err=err) for x in items)
        return out * 2 if len(out) == 1 else out
    return check


def per_wheel_sign(v, where, err):
    """+1 or -1, or two of them (right, left wheel): how a motor is mounted."""
    items = v if isinstance(v, list | tuple) else [v]
    if len(items) not in (1, 2) or any(isinstance(x, bool) or x not in (1, -1) for x in items):
        raise err(f"{where}: expected 1 or -1, or two of them (right, left), got {v!r}")
    out = tuple(int(x) for x in items)
    return out * 2 if len(out) == 1 else out


def typed_table(cls, table, where: str, err=ScenarioError, what: str = ""):
    """An instance of the frozen dataclass ``cls`` from a table: every key a field (else the
    closest field is suggested), every value through its field's ``check``."""
    import dataclasses
    import difflib

    if not isinstance(table, dict):
        raise err(f"{where}: must be a table, got {type(table).__name__} {table!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values = {}
    for key, value in table.items():
        if key not in fields:
            close = difflib.get_close_matches(key, list(fields), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else f" (known: {', '.join(fields)})"
            raise err(f"{where} unknown key '{key}'{what}{hint}")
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
