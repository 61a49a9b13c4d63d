"""The lockstep protocol's messages and the Zenoh sessions (see :mod:`bridges.zenoh`)."""

from __future__ import annotations

import json
import logging
import struct
import threading
from typing import NamedTuple

import zenoh

from bridges.options import is_loopback

from ..auth import TAG_SIZE, Forged, check, sign, verify
from ..common import BridgeError
from ..integrity import Corrupt, unseal

logger = logging.getLogger(__name__)

HDR = struct.Struct("<2sBBBIQQddH")
MAGIC, VERSION = b"FC", 4  # 3: every message ends in a CRC-32C (bridges.integrity); 4: and a tag (bridges.auth)
DESCRIBE, SETUP, EVAL, STEP, TERMINATE, SAMPLE, EXTRA, EVAL_STEP, EVAL_THEN_STEP = 1, 2, 3, 4, 5, 6, 7, 8, 9
OK, ERROR, MALFORMED, STALE, CORRUPT = 0, 1, 2, 3, 4  # CORRUPT: the request failed its checksum
KINDS = {DESCRIBE, SETUP, EVAL, STEP, TERMINATE, SAMPLE, EXTRA, EVAL_STEP, EVAL_THEN_STEP}
DEFAULT_LISTEN = "tcp/127.0.0.1:0"
LINK_LEASE_MS = 3000


class Malformed(ValueError):
    counter = "malformed"  # the Counters field a rejected message is counted in


class Corrupted(Malformed, Corrupt):
    """A message whose CRC-32C does not match: changed on the way."""

    counter = "corrupt"


class Unauthentic(Malformed, Forged):
    """A message whose checksum holds and whose tag does not: made without the session's key
    (``message``: what it claims to be)."""

    counter = "forged"

    def __init__(self, text, message):
        super().__init__(text)
        self.message = message


class Message(NamedTuple):
    kind: int
    status: int
    seq: int
    step: int
    t: float
    dt: float
    values: list
    text: str
    session: int


def encode(kind, status, seq, step, t, dt, values=(), text: str = "", session: int = 0, key: bytes = b"") -> bytes:
    """A message: header, values, text, the tag under ``key`` (:mod:`bridges.auth`), CRC-32C."""
    n = len(values)
    body = (HDR.pack(MAGIC, VERSION, kind, status, seq & 0xFFFFFFFF, session & 0xFFFFFFFFFFFFFFFF,
                     step & 0xFFFFFFFFFFFFFFFF, t, dt, n)
            + struct.pack(f"<{n}d", *values) + text.encode())
    return sign(body, key)


def decode(buf: bytes, key=None) -> Message:
    """The message in ``buf``; raises :class:`Malformed` (:class:`Corrupted`: checksum,
    :class:`Unauthentic`: tag). ``key``: the key its tag is checked with (bytes), a function of
    the message giving it (None: not checked here, :func:`authenticate` later), or None."""
    try:
        buf = unseal(buf)
    except Corrupt as exc:
        raise Corrupted(str(exc)) from None
    if len(buf) < HDR.size + TAG_SIZE:
        raise Malformed(f"{len(buf)} bytes, shorter than the {HDR.size}-byte header and the {TAG_SIZE}-byte tag")
    magic, version, kind, status, seq, session, step, t, dt, n = HDR.unpack_from(buf)
    if magic != MAGIC or version != VERSION:
        raise Malformed(f"magic/version {magic!r}/{version}, expected {MAGIC!r}/{VERSION}")
    if kind not in KINDS:
        raise Malformed(f"unknown kind {kind}")
    end, signed = HDR.size + 8 * n, len(buf) - TAG_SIZE
    if signed < end:
        raise Malformed(f"{len(buf)} bytes for {n} values and the tag (need {end + TAG_SIZE})")
    values = list(struct.unpack_from(f"<{n}d", buf, HDR.size))
    text = bytes(buf[end:signed]).decode("utf-8", "replace")
    m = Message(kind, status, seq, step, t, dt, values, text, session)
    k = key(m) if callable(key) else key
    if k is not None:
        try:
            check(k, buf[:signed], buf[signed:])
        except Forged as exc:
            raise Unauthentic(str(exc), m) from None
    return m


def authenticate(buf: bytes, key: bytes) -> None:
    """Raises :class:`Unauthentic` unless the tag of the message ``buf`` is right under ``key``:
    for a reply whose key its own text gives (SETUP) or that is checked after it was read."""
    try:
        verify(buf, key)
    except Forged as exc:
        raise Unauthentic(str(exc), None) from None


def credentials(text, name) -> int | None:
    """The ``session`` option: a nonzero 64-bit number in hex, or None (drawn per run)."""
    if text is None:
        return None
    try:
        value = int(text, 16)
    except ValueError:
        value = -1
    if not 0 < value < 2**64:
        raise BridgeError(f"component '{name}' remote: session must be 1 to 16 hex digits, not zero ({text!r})")
    return value


def forged_hint(kind: int, keyed: bool) -> str:
    """Why a reply to ``kind`` fails its tag, as the master of a key file (``keyed``) or not sees it."""
    if kind in (DESCRIBE, SETUP):
        return (": the server holds another key file than this master's" if keyed else
                ": the server holds a key file (give this master the same with key_file), or someone else answers "
                "for it")
    return ": someone else answers for the server, or the link changes messages past their checksum"


def zenoh_config(listen=None, connect=None, config_file=None, warn: bool = True) -> zenoh.Config:
    """A peer on explicit endpoints with multicast scouting off.

    ``config_file``: a Zenoh configuration file (JSON5) for what this project does not set
    itself, TLS (``transport/link/tls``: certificates, ``enable_mtls``) and access control
    (``access_control``) above all; ``listen``/``connect`` given here replace the file's."""
    if config_file is not None:
        try:
            c = zenoh.Config.from_file(str(config_file))
        except Exception as exc:
            raise BridgeError(f"{config_file}: not a usable Zenoh configuration ({exc})") from None
    else:
        c = zenoh.Config()
        c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    if listen or config_file is None:
        c.insert_json5("listen/endpoints", json.dumps(list(listen) if listen else [DEFAULT_LISTEN]))
    if connect or config_file is None:
        c.insert_json5("connect/endpoints", json.dumps(list(connect or [])))
    if config_file is None:  # a server not up yet is connected to within 1 s of its start (Zenoh's default: 4 s)
        c.insert_json5("connect/retry", '{"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}')
        # a link that delivers nothing for LINK_LEASE_MS (keep-alives every quarter of it) is closed and
        # opened again: a byte changed in Zenoh's own framing can leave a receiver waiting for bytes that
        # never come (Zenoh's default: 10 s, longer than a lockstep timeout)
        c.insert_json5("transport/link/tx/lease", str(LINK_LEASE_MS))
    if warn:
        warn_exposed(c)
    return c


def warn_exposed(c: zenoh.Config) -> None:
    """A warning if ``c`` listens beyond loopback without TLS."""
    exposed = [ep for ep in _config_list(c, "listen/endpoints") if not ep.startswith("tls/") and not is_loopback(ep)]
    if exposed:
        logger.warning("Zenoh listens on %s without TLS: anyone who reaches it can join the session (give a Zenoh "
                       "configuration with TLS, see docs/how-to/secure-links.md)", ", ".join(exposed))


def exposed_endpoints(c: zenoh.Config) -> list:
    """The endpoints of ``c`` that reach beyond loopback: where it listens, and where it
    connects to (a router there forwards to anyone who reaches it)."""
    return [ep for key in ("listen/endpoints", "connect/endpoints") for ep in _config_list(c, key)
            if not is_loopback(ep) and not ep.startswith("unixsock-stream/")]


def refuse_exposed(c: zenoh.Config, keyed: bool, open_link: bool, what: str) -> None:
    """A BridgeError in one line if ``c`` reaches beyond loopback and there is no key file,
    unless ``open_link`` (told to let in anyone who reaches it)."""
    exposed = exposed_endpoints(c)
    if exposed and not keyed and not open_link:
        raise BridgeError(f"refusing to {what} on {', '.join(exposed)} (beyond loopback) without a key file: give "
                          "--key-file (formation keygen writes one), or --open to let in anyone who reaches it")


def _config_list(c: zenoh.Config, key: str) -> list:
    try:
        v = json.loads(c.get_json(key))
    except Exception:
        return []
    if isinstance(v, dict):  # per-mode endpoints {"peer": [...], ...}
        v = [e for eps in v.values() for e in (eps or [])]
    return [str(e) for e in v or []]


def _as_list(v):
    if v is None or v == "":
        return []
    if isinstance(v, str):
        return [s.strip() for s in v.split(",") if s.strip()]
    return list(v)


_SESSIONS: dict = {}  # (listen, connect) -> [session, users]
_SESSIONS_LOCK = threading.Lock()


def acquire_session(listen, connect, config_file=None) -> zenoh.Session:
    """A session per (listen, connect, config), shared by the remote components of a run and
    closed with the last of them: a participant restarted between runs is reached afresh."""
    key = (tuple(listen), tuple(connect), config_file)
    with _SESSIONS_LOCK:
        entry = _SESSIONS.get(key)
        if entry is None:
            try:
                session = zenoh.open(zenoh_config(listen, connect, config_file))
            except BridgeError:
                raise
            except Exception as exc:
                raise BridgeError(f"Zenoh session on {', '.join(listen) or 'the configured endpoints'} could not be "
                                  f"opened ({exc})") from None
            entry = _SESSIONS[key] = [session, 0]
        entry[1] += 1
        return entry[0]


def release_session(session) -> None:
    with _SESSIONS_LOCK:
        for key, entry in list(_SESSIONS.items()):
            if entry[0] is session:
                entry[1] -= 1
                if entry[1] <= 0:
                    del _SESSIONS[key]
                    close_session(session, ", ".join(key[0] + key[1]))
                return


def close_session(session, where: str = "") -> None:
    """Close a Zenoh session; a close that fails (``close operation timed out`` after a long
    stall) is logged, never raised: the run's results do not depend on it."""
    try:
        session.close()
    except Exception as exc:
        logger.warning("Zenoh session%s did not close cleanly: %s", f" on {where}" if where else "", exc)


def accept_sample(payload: bytes, session: int, n_values: int, last_seq, counters, key: bytes = b"") -> Message | None:
    """A free-running SAMPLE of ``session`` with ``n_values`` values newer than ``last_seq``
    (None: the first) and a right tag under ``key``, else None with the reason counted
    (malformed, corrupt, forged, foreign, duplicate, stale). A SAMPLE of the session with an
    ERROR status (the other side stopped) is returned for the caller to raise."""
    try:
        m = decode(payload, key=lambda h: key if h.session == session else None)
    except Malformed as exc:
        counters.reject(exc.counter, "sample", exc)
        return None
    if m.session != session:
        counters.add("foreign")
        return None
    if m.kind == SAMPLE and m.status == ERROR:
        return m
    if m.kind != SAMPLE or len(m.values) != n_values:
        counters.add("malformed")
        return None
    if last_seq is not None and m.seq <= last_seq:
        counters.add("duplicate" if m.seq == last_seq else "stale")
        return None
    counters.add("received")
    return m
