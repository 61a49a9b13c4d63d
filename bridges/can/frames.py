"""The frame layout of a CAN component, stated once: ids of a block, signals, CONTROL and STATUS
(see the package documentation, :mod:`bridges.can`)."""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass, field

from ..common import BridgeError
from ..integrity import crc8_update

# unit -> (scale = quantization, physical limit): raw range of 28 bits signed is +-134217727
SCALES = {
    "m": (1e-5, 1000.0), "rad": (1e-6, 100.0), "m/s": (1e-6, 100.0), "rad/s": (1e-6, 100.0),
    "m/s2": (1e-5, 1000.0), "rad/s2": (1e-5, 1000.0), "N": (1e-5, 1000.0), "N.m": (1e-5, 1000.0),
    "s": (1e-4, 10000.0), "": (1e-6, 100.0),
}
DEFAULT_SCALE = (1e-6, 100.0)
RAW_MAX = (1 << 27) - 1
MASK28 = (1 << 28) - 1
IN_OFF, OUT_OFF, FLAGS_OFF, CONTROL_OFF, STATUS_OFF = 0x00, 0x20, 0x7C, 0x7E, 0x7F
RESET, EVAL, STEP, TERMINATE, EVAL_STEP = 1, 2, 3, 4, 5  # EVAL_STEP: answer at t, then step
BLOCK = 0x80


@dataclass(frozen=True)
class SignalSpec:
    variable: str  # FMU variable name
    signal: str  # DBC signal name
    unit: str
    scale: float
    limit: float


@dataclass
class CanLayout:
    """Which FMU variables go into which frame, with scaling and ranges."""

    base_id: int
    inputs: list  # [SignalSpec]
    outputs: list  # [SignalSpec] (Real)
    flags: list = field(default_factory=list)  # [SignalSpec] (Boolean outputs)

    @property
    def control_id(self) -> int:
        return self.base_id + CONTROL_OFF

    @property
    def status_id(self) -> int:
        return self.base_id + STATUS_OFF

    @property
    def flags_id(self) -> int:
        return self.base_id + FLAGS_OFF

    def in_frames(self) -> int:
        return (len(self.inputs) + 1) // 2

    def out_frames(self) -> int:
        return (len(self.outputs) + 1) // 2


def signal_name(variable: str) -> str:
    """A DBC (C identifier) name for an FMU variable: ``x_hat[1]`` -> ``x_hat_1``."""
    return re.sub(r"[^A-Za-z0-9_]", "_", variable).strip("_")


def _spec(v) -> SignalSpec:
    scale, limit = SCALES.get(v.unit, DEFAULT_SCALE)
    return SignalSpec(v.name, signal_name(v.name), v.unit, scale, limit)


def layout_for(variables: dict, base_id: int, inputs=None, outputs=None) -> CanLayout:
    """The layout of a component: all Real inputs and outputs (or the given subsets, in order),
    plus its Boolean outputs in one flags frame."""
    if base_id % BLOCK or not (0 <= base_id <= 0x780):
        raise BridgeError(f"CAN base id 0x{base_id:x}: must be a multiple of 0x80 in 0x000..0x780")
    real_in = [n for n, v in variables.items() if v.causality == "input" and v.type == "Real"]
    real_out = [n for n, v in variables.items() if v.causality == "output" and v.type == "Real"]
    ins = list(inputs) if inputs is not None else real_in
    outs = list(outputs) if outputs is not None else real_out
    for n in ins + outs:
        if n not in variables:
            raise BridgeError(f"CAN layout: no variable named {n!r}")
    flags = [n for n, v in variables.items() if v.causality == "output" and v.type == "Boolean"]
    if (len(ins) + 1) // 2 > OUT_OFF - IN_OFF or (len(outs) + 1) // 2 > FLAGS_OFF - OUT_OFF or len(flags) > 64:
        raise BridgeError(f"CAN layout: {len(ins)} inputs / {len(outs)} outputs / {len(flags)} flags do not fit "
                          f"one block of 0x80 ids")
    return CanLayout(base_id, [_spec(variables[n]) for n in ins], [_spec(variables[n]) for n in outs],
                     [_spec(variables[n]) for n in flags])


def quantize(value: float, s: SignalSpec) -> int:
    """Raw integer of a physical value; raises ValueError outside the signal's range."""
    if not (-s.limit <= value <= s.limit):
        raise ValueError(f"{s.variable} = {value!r} outside [{-s.limit}, {s.limit}] {s.unit}")
    return int(round(value / s.scale))


def pack(raw_a: int, raw_b: int, counter: int) -> bytes:
    return ((raw_a & MASK28) | ((raw_b & MASK28) << 28) | ((counter & 0xFF) << 56)).to_bytes(8, "little")


def unpack(data: bytes) -> tuple[int, int, int]:
    x = int.from_bytes(data, "little")
    a, b = x & MASK28, (x >> 28) & MASK28
    if a & (1 << 27):
        a -= 1 << 28
    if b & (1 << 27):
        b -= 1 << 28
    return a, b, (x >> 56) & 0xFF


def encode_values(specs, values, counter) -> list[bytes]:
    frames = []
    for i in range(0, len(specs), 2):
        a = quantize(values[i], specs[i])
        b = quantize(values[i + 1], specs[i + 1]) if i + 1 < len(specs) else 0
        frames.append(pack(a, b, counter))
    return frames


def decode_frame(specs, j, data):
    """Physical values of frame j of ``specs`` and its counter; ValueError if out of range."""
    a, b, counter = unpack(data)
    out = []
    for k, raw in ((2 * j, a), (2 * j + 1, b)):
        if k < len(specs):
            s = specs[k]
            if abs(raw) * s.scale > s.limit * (1 + 1e-12):
                raise ValueError(f"{s.variable}: raw {raw} outside the range +-{s.limit} {s.unit}")
            out.append(raw * s.scale)
    return out, counter


# CONTROL: command, exchange counter, step number, dt [0.1 ms]; STATUS: status, counter, step,
# CRC-8 of the input frames and CONTROL the node received, CRC-8 of its output frames, flags
# and the STATUS's first 6 bytes (:func:`exchange_crc`)
CONTROL = struct.Struct("<BBIH")
STATUS = struct.Struct("<BBIBB")
STATUS_HEAD = struct.Struct("<BBI")
DT_SCALE = 1e-4  # [s] per unit of CONTROL's dt


def control_frame(command: int, counter: int, step: int, dt: float) -> bytes:
    return CONTROL.pack(command, counter & 0xFF, step & 0xFFFFFFFF, int(round(dt / DT_SCALE)))


def read_control(data: bytes) -> tuple[int, int, int, float]:
    """(command, counter, step, dt [s]) of a CONTROL frame."""
    command, counter, step, dt_raw = CONTROL.unpack(data)
    return command, counter, step, dt_raw * DT_SCALE


def exchange_crc(frames) -> int:
    """CRC-8/SAE-J1850 over the data of ``frames`` (bytes each) in order: the input frames and
    CONTROL of an exchange (``crc_in``), or its output frames, flags frame and STATUS head
    (``crc_out``)."""
    reg = 0xFF
    for data in frames:
        reg = crc8_update(data, reg)
    return reg ^ 0xFF


def status_frame(status: int, counter: int, step: int, received=(), answered=()) -> bytes:
    """STATUS of an exchange: ``received``, the data of the input frames and CONTROL the node
    acted on; ``answered``, the data of the output (and flags) frames it sends before this."""
    head = STATUS_HEAD.pack(status, counter & 0xFF, step & 0xFFFFFFFF)
    return head + bytes((exchange_crc(received), exchange_crc([*answered, head])))


def read_status(data: bytes) -> tuple[int, int, int, int, int]:
    """(status, counter, step, crc_in, crc_out) of a STATUS frame."""
    return STATUS.unpack(data)



def default_base_id(index: int) -> int:
    """The id block of the ``index``-th CAN component of a system (0x100, 0x180, ...): the
    master's default and `formation serve --can`'s, in the order given."""
    return 0x100 + BLOCK * index
