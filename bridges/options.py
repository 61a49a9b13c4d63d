"""Checks of the transports' option values: Zenoh endpoints, python-can bus arguments, CAN id
blocks, drive node ids and per-wheel values. The core's generic checks (numbers, names, typed
option tables) are in :mod:`cosim_core.checks`; these know the wire formats.
"""

from __future__ import annotations

import re

from cosim_core.checks import integer, number
from cosim_core.errors import ScenarioError

ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/(.+)$")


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


# the zenoh interface's configuration and key files (cosim_core.checks.path_fields)
bus_kwargs.paths = {"config": "read", "key_file": "read"}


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
