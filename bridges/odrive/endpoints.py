"""ODrive endpoint access over CAN (CANSimple RxSdo/TxSdo, firmware 0.6): the ids of the few
endpoints this project reads and writes, per firmware version.

An endpoint id belongs to one firmware build: ODrive publishes the list as
``flat_endpoints.json`` with each firmware release (``fw_version``, ``hw_version``, one
``{"id", "type"}`` per endpoint path). A user gives that file as the ``endpoints`` option; without
it the ids below are used, and only for the firmware and hardware they were taken from (the
drive's Get_Version answer is checked against them).

Shipped ids: firmware 0.6.10, hardware 6.2.0 (flat_endpoints.json crc 40541, as ODrive
publishes it; read from the copy in github.com/SlimeVR/SlimeVR-Testing-Gyro,
``apps/gyro-server/flat_endpoints.json``). Only the ids and types of the endpoints named in
:data:`USED` are kept here.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path

WATCHDOG_TIMEOUT, ENABLE_WATCHDOG = "axis0.config.watchdog_timeout", "axis0.config.enable_watchdog"
HEARTBEAT_RATE, ENCODER_RATE = "axis0.config.can.heartbeat_msg_rate_ms", "axis0.config.can.encoder_msg_rate_ms"
USED = (WATCHDOG_TIMEOUT, ENABLE_WATCHDOG, HEARTBEAT_RATE, ENCODER_RATE)
READ, WRITE = 0, 1  # RxSdo opcodes


@dataclass(frozen=True)
class Endpoints:
    """The endpoint ids of one firmware build."""

    fw_version: str  # "0.6.10"
    hw_version: str  # "6.2.0"
    ids: dict  # path -> (id, type)
    source: str

    def id(self, path: str) -> int:
        return self.ids[path][0]

    def encode(self, path: str, value) -> int:
        """A value as the 32 bits of RxSdo's Value."""
        kind = self.ids[path][1]
        if kind == "float":
            return struct.unpack("<I", struct.pack("<f", float(value)))[0]
        return int(bool(value)) if kind == "bool" else int(value) & 0xFFFFFFFF

    def decode(self, path: str, raw: int):
        kind = self.ids[path][1]
        if kind == "float":
            return struct.unpack("<f", struct.pack("<I", int(raw) & 0xFFFFFFFF))[0]
        return bool(raw & 1) if kind == "bool" else int(raw)


SHIPPED = {"0.6.10": Endpoints("0.6.10", "6.2.0", {WATCHDOG_TIMEOUT: (200, "float"), ENABLE_WATCHDOG: (201, "bool"),
                                                   HEARTBEAT_RATE: (231, "uint32"), ENCODER_RATE: (232, "uint32")},
                               "shipped: flat_endpoints.json of firmware 0.6.10, hardware 6.2.0 (crc 40541)")}


class EndpointsError(ValueError):
    """A flat_endpoints.json that cannot be used (one line naming the file)."""


def load(path) -> Endpoints:
    """The ids of :data:`USED` from a user's ``flat_endpoints.json``."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
        eps = doc["endpoints"]
        ids = {u: (int(eps[u]["id"]), str(eps[u]["type"])) for u in USED}
        return Endpoints(str(doc["fw_version"]), str(doc["hw_version"]), ids, f"{p}")
    except FileNotFoundError:
        raise EndpointsError(f"{p}: no such file (option endpoints)") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        what = f"no endpoint {exc}" if isinstance(exc, KeyError) else str(exc).splitlines()[0]
        raise EndpointsError(f"{p}: not ODrive's flat_endpoints.json ({what})") from None
