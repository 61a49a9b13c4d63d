"""Integrity of the messages this project defines (not the vendors' protocols).

- Zenoh: every lockstep request and reply, free-running sample and CAN-over-Zenoh gateway
  sample ends in a CRC-32C (Castagnoli) of all the bytes before it (:func:`seal`,
  :func:`unseal`). Zenoh over TCP adds no check of its own, and TCP's 16-bit sum misses
  corruption between the two checks of a proxy, a NIC offload or a broken switch.
- The lockstep CAN protocol: the STATUS frame of an exchange carries a CRC-8 (SAE J1850,
  the polynomial of AUTOSAR E2E profile 1) over the exchange's data frames (:func:`crc8`).
- The ODrive CANSimple and CiA 402 protocols are the vendors' and stay as they are (CAN's
  own 15-bit CRC protects their frames on the wire).

A message that fails its check is counted (``corrupt``), dropped and logged; a lockstep
request is then sent again. No value of such a message is ever used.
"""

from __future__ import annotations

import struct

try:
    from crc32c import crc32c as _crc32c
except ImportError:  # pragma: no cover - the [zenoh] extra installs it; CAN alone needs only crc8
    _crc32c = None

TRAILER = struct.Struct("<I")


class Corrupt(ValueError):
    """A message whose checksum does not match its bytes."""


def crc32c(data) -> int:
    if _crc32c is None:  # pragma: no cover
        raise ImportError("the 'crc32c' package is needed for Zenoh messages (pip install 'formation-cosim[zenoh]')")
    return _crc32c(data)


def seal(body: bytes) -> bytes:
    """``body`` followed by its CRC-32C (4 bytes, little-endian)."""
    return body + TRAILER.pack(crc32c(body))


def unseal(buf: bytes) -> memoryview:
    """The body of a sealed message; raises :class:`Corrupt` if the checksum does not match."""
    if len(buf) < TRAILER.size:
        raise Corrupt(f"{len(buf)} bytes, shorter than the {TRAILER.size}-byte checksum")
    view = memoryview(buf)
    body = view[:-TRAILER.size]
    (want,) = TRAILER.unpack_from(view, len(view) - TRAILER.size)
    got = crc32c(body)
    if got != want:
        raise Corrupt(f"CRC-32C {got:08x} over {len(body)} bytes, the message says {want:08x}")
    return body


def _crc8_table(poly: int = 0x1D) -> tuple:
    table = []
    for byte in range(256):
        c = byte
        for _ in range(8):
            c = ((c << 1) ^ poly) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return tuple(table)


_CRC8 = _crc8_table()


def crc8(data, crc: int = 0xFF) -> int:
    """CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, final xor 0xFF): check value 0x4B for b"123456789".
    ``crc``: the register of a previous call without its final xor (:func:`crc8_update`)."""
    return crc8_update(data, crc) ^ 0xFF


def crc8_update(data, crc: int = 0xFF) -> int:
    t = _CRC8
    for b in data:
        crc = t[crc ^ b]
    return crc
