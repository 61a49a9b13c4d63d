"""The CiA 402 / CiA 301 objects, codes and names the transport uses (one place for each)."""

from __future__ import annotations

CST, TQ = 10, 4  # modes of operation: cyclic synchronous torque, profile torque
MODE_NAMES = {CST: "cyclic synchronous torque", TQ: "profile torque"}
CST_BIT, TQ_BIT = 1 << 9, 1 << 3  # 6502h supported drive modes
MODE_BITS = ((1 << 0, "profile position (1)"), (1 << 1, "velocity (2)"), (1 << 2, "profile velocity (3)"),
             (1 << 3, "profile torque (4)"), (1 << 5, "homing (6)"), (1 << 6, "interpolated position (7)"),
             (1 << 7, "cyclic synchronous position (8)"), (1 << 8, "cyclic synchronous velocity (9)"),
             (1 << 9, "cyclic synchronous torque (10)"))
ABORT_CODES = {"fault": 1, "disable voltage": 2, "quick stop": 3}  # 6007h abort connection option codes
REQUIRED = {0x6040: "controlword", 0x6041: "statusword", 0x6060: "modes of operation",
            0x6061: "modes of operation display", 0x6071: "target torque", 0x606C: "velocity actual value"}
MASTER_NODE = 127  # the default node id of this master's heartbeat (option master_node_id)
MASTER_HEARTBEAT_LOSS = 0x8130  # EMCY: life guard or heartbeat error (CiA 301)
EMCY_CLASSES = (((0x0000, 0x00FF), "error reset or no error"), ((0x1000, 0x1FFF), "generic error"),
                ((0x2000, 0x2FFF), "current"), ((0x3000, 0x3FFF), "voltage"), ((0x4000, 0x4FFF), "temperature"),
                ((0x5000, 0x5FFF), "device hardware"), ((0x6000, 0x6FFF), "device software"),
                ((0x7000, 0x7FFF), "additional modules"), ((0x8000, 0x8FFF), "monitoring or communication"),
                ((0x9000, 0x9FFF), "external error"), ((0xF000, 0xFEFF), "additional functions"))
COB_FUNCTIONS = (0x080, 0x180, 0x200, 0x280, 0x300, 0x380, 0x400, 0x480, 0x500, 0x580, 0x600, 0x700)  # + node id


def emcy_name(code: int) -> str:
    """CiA 301's name of an EMCY error code's class."""
    for (lo, hi), name in EMCY_CLASSES:
        if lo <= code <= hi:
            return name
    return "device specific" if code >= 0xFF00 else "unknown class"
