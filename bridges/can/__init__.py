"""CAN bridge for hardware in the loop: a component behind a CAN bus, a DBC generated from the
FMU's modelDescription, lockstep and free-running nodes, ODrive motor drivers.

Frames of one component (11-bit ids, classic CAN, 8 bytes), block of 0x80 ids from ``base_id``:

| id | direction | content |
|---|---|---|
| base + 0x00 + i | master -> node | inputs 2i, 2i+1 |
| base + 0x20 + j | node -> master | outputs 2j, 2j+1 (Real) |
| base + 0x7C | node -> master | Boolean outputs, one bit each |
| base + 0x7E | master -> node | CONTROL: command (1 reset, 2 evaluate, 3 step, 4 terminate), counter, step, dt |
| base + 0x7F | node -> master | STATUS: status (0 ok, 1 error), counter, step (u32) |

A data frame holds two signed 28-bit signals (bits 0-27, 28-55, Intel byte order) and an 8-bit
frame counter (bits 56-63): the number of the exchange mod 256 (an exchange is one reset,
evaluate or step; a step may hold several evaluations), so a lost, repeated or late frame is
told from a fresh one. The scale of a signal follows its unit
(:data:`SCALES`): it is the signal's quantization. Lockstep: the master sends the input frames
and CONTROL; the node answers its output frames, then STATUS, within the deadline.
Free-running: the node sends its output frames cyclically with a running counter; the master
sends inputs each step and reads the latest outputs.

CAN frames carry no sender, so sequence is the protection: a node honours RESET only when it
is not in a run (never set up, after TERMINATE, or silent for the lease, default 10 s), and
EVALUATE/STEP only with the next exchange counter (or the last one again: answered from the
cache); anything else is ignored and counted. The master, which never hears its own frames,
stops the run with one error when it sees a frame in the master -> node direction of its
block that it did not send: another participant is driving its node.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from bridges import options
from cosim_core import checks
from cosim_core.transports import Transport

from ..common import START_TIMEOUT
from .buses import RecordingBus, ReplayBus, open_bus
from .dbc import layout_from_dbc, layout_to_dbc, write_dbc
from .frames import (
    BLOCK,
    CONTROL_OFF,
    DEFAULT_SCALE,
    EVAL,
    FLAGS_OFF,
    IN_OFF,
    MASK28,
    OUT_OFF,
    RAW_MAX,
    RESET,
    SCALES,
    STATUS_OFF,
    STEP,
    TERMINATE,
    CanLayout,
    SignalSpec,
    control_frame,
    decode_frame,
    default_base_id,
    encode_values,
    layout_for,
    pack,
    quantize,
    signal_name,
    status_frame,
    unpack,
)
from .node import CanNode, CanServer, serve_can
from .remote import CanRemote


@dataclass(frozen=True)
class CanOptions:
    """``[remote."<component>"]`` with ``transport = "can"``."""

    interface: str = checks.opt("socketcan", checks.text_value)  # python-can interface name
    channel: str = checks.opt("vcan0", checks.text_value)
    bus: tuple = checks.opt((), options.bus_kwargs)  # extra can.Bus keyword arguments
    base_id: int | None = checks.opt(None, options.can_base_id)  # default: 0x100 + 0x80 per CAN component
    mode: str = checks.opt("lockstep", checks.one_of("lockstep", "free-running"))
    timeout: float = checks.opt(0.5, checks.positive(3600.0))  # [s] deadline of one exchange, from the first answer on
    start_timeout: float = checks.opt(START_TIMEOUT, checks.positive(86400.0))  # [s] a node still booting
    dbc: str | None = checks.opt(None, checks.read_path)  # a DBC to use instead of the generated layout
    signals: str = checks.opt("all", checks.one_of("all", "used"))
    record: str | None = checks.opt(None, checks.written_path)  # python-can log of the run's frames
    replay: str | None = checks.opt(None, checks.read_path)  # a recorded log: no node needed


def _remote(name, spec, system_name, options, index):
    if options.base_id is None:  # several CAN components get disjoint id blocks
        options = dataclasses.replace(options, base_id=default_base_id(index))
    return CanRemote(name, spec, system_name, options=options)


def add_arguments(group) -> None:
    group.add_argument("--interface", default="socketcan", help="python-can interface (CAN)")
    group.add_argument("--channel", default="vcan0", help="python-can channel (CAN)")
    group.add_argument("--dbc", help="DBC file of the served component (CAN; default: generated)")


TRANSPORT = Transport("can", CanOptions, _remote, serve_can, add_arguments,
                      "a component as a CAN node (formation serve --can, an ECU, any python-can bus)")

__all__ = [
    "BLOCK",
    "CONTROL_OFF",
    "CanLayout",
    "CanNode",
    "CanOptions",
    "CanRemote",
    "CanServer",
    "DEFAULT_SCALE",
    "EVAL",
    "FLAGS_OFF",
    "IN_OFF",
    "MASK28",
    "OUT_OFF",
    "RAW_MAX",
    "RESET",
    "RecordingBus",
    "ReplayBus",
    "SCALES",
    "STATUS_OFF",
    "STEP",
    "SignalSpec",
    "TERMINATE",
    "TRANSPORT",
    "control_frame",
    "decode_frame",
    "default_base_id",
    "encode_values",
    "layout_for",
    "layout_from_dbc",
    "layout_to_dbc",
    "open_bus",
    "pack",
    "quantize",
    "serve_can",
    "signal_name",
    "status_frame",
    "unpack",
    "write_dbc",
]
