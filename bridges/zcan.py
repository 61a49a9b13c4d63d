"""The sample format of the CAN bus over Zenoh (:mod:`bridges.gateway`): ``ZCAN`` version,
the sender's id, a sequence number, the origin and the frames; a CRC-32C at the end."""

from __future__ import annotations

import logging
import struct

import can

from .auth import Forged, sign, verify
from .common import warn_later

logger = logging.getLogger(__name__)

MAGIC, VERSION = b"ZCAN", 4  # 3: each sample ends in a CRC-32C (bridges.integrity); 4: and a tag (bridges.auth)
HEAD = struct.Struct("<4sBIIIH")  # magic, version, sender, seq, origin, count
FRAME = struct.Struct("<dIBBB")  # timestamp, arbitration id, flags, dlc, data length
EXT, RTR, ERR, FD, BRS, ESI = 1, 2, 4, 8, 16, 32


def encode_frames(sender: int, seq: int, msgs, origin: int = 0, key: bytes = b"") -> bytes:
    """A sample of ``msgs``, tagged under ``key`` (:func:`bridges.auth.bus_key`); ``origin``:
    on the bus, the client whose frames these are (0: the bus's); sent to the gateway, the
    gateway's id (0: not heard yet)."""
    out = [HEAD.pack(MAGIC, VERSION, sender, seq, origin, len(msgs))]
    for m in msgs:
        flags = ((EXT if m.is_extended_id else 0) | (RTR if m.is_remote_frame else 0) | (ERR if m.is_error_frame else 0)
                 | (FD if m.is_fd else 0) | (BRS if m.bitrate_switch else 0) | (ESI if m.error_state_indicator else 0))
        data = bytes(m.data or b"")
        out.append(FRAME.pack(float(m.timestamp or 0.0), m.arbitration_id, flags, m.dlc, len(data)))
        out.append(data)
    return sign(b"".join(out), key)


def decode_frames(buf: bytes, key: bytes = b"") -> tuple[int, int, list]:
    """(sender, seq, [can.Message]); ValueError for anything else (:func:`decode_sample` also
    gives the origin)."""
    sender, seq, _, msgs = decode_sample(buf, key)
    return sender, seq, msgs


def decode_sample(buf: bytes, key: bytes = b"") -> tuple[int, int, int, list]:
    """(sender, seq, origin, [can.Message]); ValueError for anything else (:class:`Corrupt`: its
    checksum does not match, :class:`bridges.auth.Forged`: its tag under ``key``)."""
    buf = verify(buf, key)
    if len(buf) < HEAD.size:
        raise ValueError(f"{len(buf)} bytes: not a ZCAN sample")
    magic, version, sender, seq, origin, count = HEAD.unpack_from(buf)
    if magic != MAGIC or version != VERSION:
        raise ValueError(f"not a ZCAN v{VERSION} sample ({magic!r} v{version})")
    off, msgs = HEAD.size, []
    for _ in range(count):
        if off + FRAME.size > len(buf):
            raise ValueError("truncated ZCAN sample")
        ts, arb, flags, dlc, n = FRAME.unpack_from(buf, off)
        off += FRAME.size
        if n > 64 or off + n > len(buf):
            raise ValueError("truncated ZCAN frame data")
        data = bytes(buf[off:off + n])
        off += n
        msgs.append(can.Message(timestamp=ts, arbitration_id=arb, is_extended_id=bool(flags & EXT),
                                is_remote_frame=bool(flags & RTR), is_error_frame=bool(flags & ERR),
                                is_fd=bool(flags & FD), bitrate_switch=bool(flags & BRS),
                                error_state_indicator=bool(flags & ESI), dlc=dlc, data=data, check=False))
    if off != len(buf):
        raise ValueError(f"{len(buf) - off} bytes after the frames")
    return sender, seq, origin, msgs


def count_corrupt(count: int, what: str, exc) -> int:
    """A sample that failed its checksum or its tag: dropped (its frames never reach a bus or a
    client), counted, logged (the first 5, then every 1000th)."""
    count += 1
    if count <= 5 or count % 1000 == 0:
        check = "authentication tag" if isinstance(exc, Forged) else "checksum"
        warn_later("can-gateway: %s failed the %s, dropped (%s; %d so far)", what, check, exc, count)
    return count


class SeqCheck:
    """Sequence numbers per sender: gaps counted as lost, older numbers as reordered."""

    def __init__(self):
        self.last: dict = {}
        self.lost = self.reordered = 0

    def accept(self, sender: int, seq: int) -> bool:
        prev = self.last.get(sender)
        if prev is not None:
            if seq <= prev:
                self.reordered += 1
                return False
            self.lost += seq - prev - 1
        self.last[sender] = seq
        return True
