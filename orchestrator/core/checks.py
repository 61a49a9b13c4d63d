"""Checks of the values users give (scenarios, SSP annotations, CLI): types, bounds, names.

Every check names where the value came from (file and element) and what was expected, and
raises the given error class (a :class:`~orchestrator.core.errors.FormationError`); values from SSP
annotations arrive as strings and are converted here.
"""

from __future__ import annotations

import math
import re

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


_COMMON = {"transport": None, "mode": ("lockstep", "free-running"), "timeout": "pos"}
_REMOTE = {
    "zenoh": {"connect": "endpoints", "listen": "endpoints", "key": "text", "system": "name", "max_age": "pos",
              "log": "text", "config": "text"},
    "can": {"interface": "text", "channel": "text", "base_id": "base_id", "dbc": "text", "signals": ("all", "used"),
            "record": "text", "replay": "text", "device": ("odrive",), "node_ids": "node_ids"},
}


def remote_spec(spec, where, err=ScenarioError) -> dict:
    """A ``[remote."<component>"]`` table (or SSP remote annotation) checked and typed."""
    if not isinstance(spec, dict):
        raise err(f"{where}: must be a table, got {type(spec).__name__} {spec!r}")
    transport = spec.get("transport")
    if transport not in _REMOTE:
        raise err(f"{where}: transport must be one of {', '.join(map(repr, _REMOTE))}, got {transport!r}")
    schema = {**_COMMON, **_REMOTE[transport]}
    out = {"transport": transport}
    for key, value in spec.items():
        if key == "transport":
            continue
        kind = schema.get(key)
        if key not in schema:
            raise err(f"{where}: unknown key '{key}' for transport {transport!r} (known: {', '.join(schema)})")
        w = f"{where} {key}"
        if isinstance(kind, tuple):
            out[key] = choice(value, w, kind, err)
        elif kind == "pos":
            out[key] = number(value, w, 0.0, 3600.0, lo_open=True, err=err)
        elif kind == "endpoints":
            out[key] = endpoints(value, w, err)
        elif kind == "text":
            out[key] = text(value, w, err)
        elif kind == "name":
            out[key] = safe_name(value, w, err)
        elif kind == "base_id":
            v = integer(value, w, 0, 0x780, err)
            if v % 0x80:
                raise err(f"{w}: 0x{v:x} is not a multiple of 0x80")
            out[key] = v
        elif kind == "node_ids":
            items = value.split(",") if isinstance(value, str) else value
            if not isinstance(items, list) or len(items) != 2:
                raise err(f"{w}: expected two ODrive node ids (right, left), got {value!r}")
            out[key] = [integer(x, w, 0, 63, err) for x in items]
    return out
