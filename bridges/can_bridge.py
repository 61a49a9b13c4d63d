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
import logging
import math
import re
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import can

from orchestrator.core import checks
from orchestrator.core.component import Component, describe_fmu
from orchestrator.core.transports import Transport, parse_options

from .common import BridgeError, BridgeProtocolError, BridgeTimeout, Counters, HostedComponent, RemoteInputs

logger = logging.getLogger(__name__)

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
RESET, EVAL, STEP, TERMINATE = 1, 2, 3, 4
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


def control_frame(command: int, counter: int, step: int, dt: float) -> bytes:
    return struct.pack("<BBIH", command, counter & 0xFF, step & 0xFFFFFFFF, int(round(dt * 1e4)))


def status_frame(status: int, counter: int, step: int) -> bytes:
    return struct.pack("<BBIxx", status, counter & 0xFF, step & 0xFFFFFFFF)


# --- DBC -------------------------------------------------------------------------------------


def layout_to_dbc(layout: CanLayout, node: str, cycle_time_ms: int | None = None):
    """A cantools database of the layout (node = the served component, ECU = the master)."""
    from cantools.database import Database
    from cantools.database.can import Message, Node, Signal
    from cantools.database.conversion import BaseConversion

    node_name = signal_name(node) or "node"

    def signals(specs, j):
        out = []
        for k, start in ((2 * j, 0), (2 * j + 1, 28)):
            if k < len(specs):
                s = specs[k]
                out.append(Signal(s.signal, start, 28, "little_endian", True,
                                  conversion=BaseConversion.factory(scale=s.scale, offset=0.0),
                                  minimum=-s.limit, maximum=s.limit, unit=s.unit or None,
                                  comment=f"FMU variable {s.variable}"))
        out.append(Signal(f"counter_{j}", 56, 8, "little_endian", False, minimum=0, maximum=255,
                          comment="frame counter: exchange number mod 256"))
        return out

    msgs = []
    for j in range((len(layout.inputs) + 1) // 2):
        msgs.append(Message(layout.base_id + IN_OFF + j, f"{node_name}_in_{j}", 8, signals(layout.inputs, j),
                            senders=["master"], cycle_time=cycle_time_ms, comment="inputs to the node"))
    for j in range((len(layout.outputs) + 1) // 2):
        msgs.append(Message(layout.base_id + OUT_OFF + j, f"{node_name}_out_{j}", 8, signals(layout.outputs, j),
                            senders=[node_name], cycle_time=cycle_time_ms, comment="outputs of the node"))
    if layout.flags:
        msgs.append(Message(layout.flags_id, f"{node_name}_flags", 8,
                            [Signal(s.signal, i, 1, "little_endian", False, minimum=0, maximum=1,
                                    comment=f"FMU variable {s.variable}") for i, s in enumerate(layout.flags)],
                            senders=[node_name]))
    msgs.append(Message(layout.control_id, f"{node_name}_control", 8, [
        Signal("command", 0, 8, minimum=1, maximum=4, comment="1 reset, 2 evaluate, 3 step, 4 terminate"),
        Signal("counter", 8, 8, minimum=0, maximum=255, comment="exchange number mod 256"),
        Signal("step", 16, 32, minimum=0, maximum=2 ** 32 - 1),
        Signal("dt", 48, 16, conversion=BaseConversion.factory(scale=1e-4, offset=0.0), minimum=0, maximum=6.5535,
               unit="s")], senders=["master"]))
    msgs.append(Message(layout.status_id, f"{node_name}_status", 8, [
        Signal("status", 0, 8, minimum=0, maximum=1, comment="0 ok, 1 error"),
        Signal("counter", 8, 8, minimum=0, maximum=255),
        Signal("step", 16, 32, minimum=0, maximum=2 ** 32 - 1)], senders=[node_name]))
    return Database(messages=msgs, nodes=[Node("master"), Node(node_name)])


def write_dbc(layout: CanLayout, node: str, path) -> Path:
    import cantools

    path = Path(path)
    cantools.database.dump_file(layout_to_dbc(layout, node), str(path))
    return path


def layout_from_dbc(path, variables: dict) -> CanLayout:
    """Read a layout back from a DBC written by :func:`write_dbc` (users may edit ids)."""
    import cantools

    db = cantools.database.load_file(str(path), strict=True)
    ins, outs, base = [], [], None
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        for s in m.signals:
            if s.comment and s.comment.startswith("FMU variable "):
                var = s.comment[len("FMU variable "):]
                if var not in variables:
                    raise BridgeError(f"{path}: signal {s.name} names unknown variable {var!r}")
                spec = SignalSpec(var, s.name, s.unit or "", s.scale, s.maximum)
                if "_in_" in m.name:
                    ins.append(spec)
                elif "_out_" in m.name:
                    outs.append(spec)
        if m.name.endswith("_control"):
            base = m.frame_id - CONTROL_OFF
    if base is None:
        raise BridgeError(f"{path}: no *_control message")
    flags = [s for n, v in variables.items() if v.causality == "output" and v.type == "Boolean"
             for s in [_spec(v)]]
    return CanLayout(base, ins, outs, flags)


# --- buses -----------------------------------------------------------------------------------


def open_bus(interface: str, channel, **kw) -> can.BusABC:
    """A python-can bus by interface name and channel (socketcan, udp_multicast, virtual, ...)."""
    try:
        return can.Bus(interface=interface, channel=channel, **kw)
    except Exception as exc:
        raise BridgeError(f"CAN bus {interface}:{channel} could not be opened: {exc}") from None


class ReplayBus(can.BusABC):
    """Plays back the frames a recorded run received (python-can log: .log, .asc, ...); what is
    sent is compared with what was sent then."""

    def __init__(self, path, **kw):
        self.channel_info = f"replay of {path}"
        msgs = list(can.LogReader(str(path)))
        self._rx = [m for m in msgs if m.is_rx]
        self._tx = [m for m in msgs if not m.is_rx]
        self._i = self._j = 0
        self.mismatched_tx = 0
        super().__init__(channel=None, **kw)

    def send(self, msg, timeout=None):
        if self._j < len(self._tx):
            rec = self._tx[self._j]
            if rec.arbitration_id != msg.arbitration_id or bytes(rec.data) != bytes(msg.data):
                self.mismatched_tx += 1
        self._j += 1

    def _recv_internal(self, timeout):
        if self._i >= len(self._rx):
            return None, False
        m = self._rx[self._i]
        self._i += 1
        return m, False

    def shutdown(self):
        super().shutdown()


class RecordingBus:
    """Wraps a bus: every frame sent and received goes to a python-can log writer."""

    def __init__(self, bus, path):
        self.bus = bus
        self.writer = can.Logger(str(path))

    def send(self, msg, timeout=None):
        self.bus.send(msg, timeout)
        rec = can.Message(timestamp=time.time(), arbitration_id=msg.arbitration_id, data=msg.data,
                          is_extended_id=msg.is_extended_id, is_rx=False, channel=msg.channel)
        self.writer.on_message_received(rec)

    def recv(self, timeout=None):
        msg = self.bus.recv(timeout)
        if msg is not None:
            msg.is_rx = True
            self.writer.on_message_received(msg)
        return msg

    def shutdown(self):
        self.writer.stop()
        self.bus.shutdown()


# --- master side -------------------------------------------------------------------------------


class CanRemote(RemoteInputs, Component):
    """A component on a CAN bus, behind the same protocol as a local FMU (options:
    :class:`CanOptions`, from ``spec.remote`` unless given). The interface (variables) is the
    FMU's (``spec.source``)."""

    def __init__(self, name: str, spec, system_name: str = "formation", bus=None, options=None):
        o = options or parse_options(spec.remote or {}, f"component '{name}'", BridgeError)[1]
        self.name, self.mode, self.timeout = name, o.mode, o.timeout
        self.base_id = default_base_id(0) if o.base_id is None else o.base_id
        self.md, self.variables = describe_fmu(spec.source)
        self.dbc, self.signals = o.dbc, o.signals
        r = {"interface": o.interface, "channel": o.channel, "replay": o.replay, "record": o.record}
        self.counters = Counters()
        self._sent: dict = {}
        self._answered: tuple = (-1, {})  # counter and frames of the last exchange answered
        self.where = f"{r.get('interface', 'socketcan')}:{r.get('channel', 'vcan0')}"
        if bus is not None:
            self.bus = bus
        elif r.get("replay"):
            self.bus = ReplayBus(r["replay"])
            self.where = f"replay {r['replay']}"
        else:
            self.bus = open_bus(r.get("interface", "socketcan"), r.get("channel", "vcan0"))
        if r.get("record"):
            self.bus = RecordingBus(self.bus, r["record"])
        self.t, self.k = 0.0, 0

    def setup(self, start_time, stop_time, parameters, inputs, outputs):
        if self.dbc:
            layout = layout_from_dbc(self.dbc, self.variables)
        elif self.signals == "used":
            layout = layout_for(self.variables, self.base_id, inputs, outputs)
        else:
            layout = layout_for(self.variables, self.base_id)
        self.layout = layout
        names_in = [s.variable for s in layout.inputs]
        names_out = [s.variable for s in layout.outputs]
        missing = [n for n in inputs if n not in names_in] + [n for n in outputs if n not in names_out]
        if missing:
            raise BridgeError(f"component '{self.name}': {missing[0]!r} is not in its CAN layout")
        self.in_pos = [names_in.index(n) for n in inputs]
        self.out_pos = [names_out.index(n) for n in outputs]
        self.frame_values = [0.0] * len(layout.inputs)
        self.all_out = [0.0] * len(layout.outputs)
        self.flag_values = [0.0] * len(layout.flags)
        self.in_values = [0.0] * len(inputs)
        self.t, self.k, self.h = start_time, 0, 0.0
        self.feedthrough = self.has_feedthrough(self.variables, list(inputs), list(outputs))
        self._dirty = False
        self.start_time = start_time
        self.xseq = -1
        if self.mode == "lockstep":
            self._exchange(RESET, 0, start_time, "reset")
        else:
            self._latest = {}
            self._last_rx = time.perf_counter()
        return None

    def _send(self, arb, data):
        self.bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
        self._sent[arb] = data
        self.counters.add("sent")

    def _foreign(self, msg, t, what):
        """A master -> node frame we did not send (an echo of ours is identical and ignored)."""
        if self._sent.get(msg.arbitration_id) == bytes(msg.data):
            return
        if msg.dlc != 8 or len(msg.data) != 8:
            self.counters.add("malformed")  # a node rejects these too: harmless
            return
        self.counters.add("foreign")
        raise BridgeProtocolError(self.name, t, f"{what}: frame 0x{msg.arbitration_id:03x} "
                                                f"[{bytes(msg.data).hex()}] on {self.where} was not sent by this "
                                                "master: another participant is driving the node; run stopped")

    def _exchange(self, command, step, t, what):
        lay = self.layout
        self.xseq += 1
        counter = self.xseq & 0xFF
        for i, v in zip(self.in_pos, self.in_values):
            self.frame_values[i] = v
        try:
            frames = encode_values(lay.inputs, self.frame_values, counter)
        except ValueError as exc:
            raise BridgeProtocolError(self.name, t, f"{what}: input out of the DBC range: {exc}") from None
        for j, data in enumerate(frames):
            self._send(lay.base_id + IN_OFF + j, data)
        dt = self.h if command == STEP else 0.0
        self._send(lay.control_id, control_frame(command, counter, step, dt))
        got, accepted = set(), {}
        deadline = time.perf_counter() + self.timeout
        n_out = lay.out_frames()
        while True:
            left = deadline - time.perf_counter()
            if left <= 0:
                raise BridgeTimeout(self.name, t, f"no answer to {what} (step {step}) on {self.where} within "
                                                  f"{self.timeout:g} s ({len(got)}/{n_out} output frames)")
            msg = self.bus.recv(timeout=left)
            if msg is None:
                continue
            arb = msg.arbitration_id
            if msg.is_extended_id or not (lay.base_id <= arb < lay.base_id + BLOCK):
                continue  # someone else's traffic
            off = arb - lay.base_id
            if off < OUT_OFF or off == CONTROL_OFF:
                self._foreign(msg, t, what)  # master -> node direction: only ours (echoed) may appear
                continue
            if off >= OUT_OFF + n_out and off not in (FLAGS_OFF, STATUS_OFF):
                self.counters.add("unexpected_key")
                continue
            if msg.dlc != 8 or len(msg.data) != 8:
                self.counters.add("malformed")
                continue
            data = bytes(msg.data)
            if off == STATUS_OFF:
                status, c, s_step = struct.unpack("<BBIxx", data)
                if c != counter or s_step != (step & 0xFFFFFFFF):
                    self._stale(arb, data, c, t, what)
                    continue
                self._same_answer(arb, data, accepted, counter, t, what)
                if status != 0:
                    raise BridgeProtocolError(self.name, t, f"{what}: the node reported an error (status {status})")
                if len(got) < n_out:
                    raise BridgeProtocolError(self.name, t, f"{what}: status before {n_out - len(got)} of "
                                                            f"{n_out} output frames (frames lost)")
                self.counters.add("received")
                self._answered = (counter, accepted)
                return
            if off == FLAGS_OFF:
                bits = int.from_bytes(data, "little")
                self.flag_values = [float((bits >> i) & 1) for i in range(len(lay.flags))]
                continue
            j = off - OUT_OFF
            try:
                vals, c = decode_frame(lay.outputs, j, data)
            except ValueError:
                self.counters.add("out_of_range")
                continue
            if c != counter:
                self._stale(arb, data, c, t, what)
                continue
            if j in got:
                self.counters.add("duplicate")
            self._same_answer(arb, data, accepted, counter, t, what)
            got.add(j)
            self.all_out[2 * j: 2 * j + len(vals)] = vals

    # CAN frames have no sender: a participant answering for the node shows as a second,
    # different answer to one exchange (in it, or late, after the master moved on)
    def _same_answer(self, arb, data, accepted, counter, t, what):
        if accepted.setdefault(arb, data) != data:
            self._conflict(arb, counter, accepted[arb], data, t, what)

    def _stale(self, arb, data, c, t, what):
        last_counter, last = self._answered
        if c == last_counter and last.get(arb, data) != data:
            self._conflict(arb, c, last[arb], data, t, what)
        self.counters.add("stale")

    def _conflict(self, arb, counter, first, second, t, what):
        self.counters.add("foreign")
        raise BridgeProtocolError(self.name, t, f"{what}: two different answers on 0x{arb:03x} to exchange {counter} "
                                                f"([{first.hex()}] and [{second.hex()}]) on {self.where}: another "
                                                "participant answers for the node; run stopped")

    def get_outputs(self):
        if self.mode == "lockstep" and self._dirty and self.feedthrough:
            self._exchange(EVAL, self.k, self.t, "evaluate")
            self._dirty = False
        return [self.all_out[p] for p in self.out_pos]

    def step(self, t, h):
        self.t, self.h = t, h
        if self.mode == "lockstep":
            self._exchange(STEP, self.k, t, "step")
            self._dirty = False
        else:
            self._free_step(t)
        self.k += 1

    def _free_step(self, t):
        lay = self.layout
        for i, v in zip(self.in_pos, self.in_values):
            self.frame_values[i] = v
        try:
            frames = encode_values(lay.inputs, self.frame_values, self.k)
        except ValueError as exc:
            raise BridgeProtocolError(self.name, t, f"input out of the DBC range: {exc}") from None
        for j, data in enumerate(frames):
            self._send(lay.base_id + IN_OFF + j, data)
        while True:
            msg = self.bus.recv(timeout=0.0)
            if msg is None:
                break
            off = msg.arbitration_id - lay.base_id
            if not (OUT_OFF <= off < OUT_OFF + lay.out_frames()):
                continue
            if msg.dlc != 8:
                self.counters.add("malformed")
                continue
            try:
                vals, c = decode_frame(lay.outputs, off - OUT_OFF, bytes(msg.data))
            except ValueError:
                self.counters.add("out_of_range")
                continue
            j = off - OUT_OFF
            last = self._latest.get(j)
            if last is not None and ((c - last[0]) & 0xFF) == 0:
                self.counters.add("duplicate")
                continue
            self._latest[j] = (c, time.perf_counter())
            self.all_out[2 * j: 2 * j + len(vals)] = vals
            self.counters.add("received")
        now = time.perf_counter()
        if len(self._latest) < lay.out_frames() or min(v[1] for v in self._latest.values()) < now - self.timeout:
            oldest = min((v[1] for v in self._latest.values()), default=self._last_rx)
            if now - oldest > self.timeout:
                raise BridgeTimeout(self.name, t, f"no output frames on {self.where} for {now - oldest:.3g} s")

    def get_extra(self, names):
        flags = [s.variable for s in self.layout.flags]
        return [self.flag_values[flags.index(n)] if n in flags else math.nan for n in names]

    def terminate(self):
        bus, self.bus = getattr(self, "bus", None), None
        if bus is not None and self.mode == "lockstep" and getattr(self, "layout", None) is not None:
            try:  # the node may take a RESET from the next run at once
                bus.send(can.Message(arbitration_id=self.layout.control_id, is_extended_id=False,
                                     data=control_frame(TERMINATE, self.xseq + 1, self.k, 0.0)))
            except Exception:
                logger.debug("terminate frame not sent", exc_info=True)
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:
                logger.debug("bus shutdown failed", exc_info=True)

    def stats(self) -> dict:
        d = {"transport": "can", "mode": self.mode, "bus": self.where, **self.counters.as_dict()}
        if isinstance(getattr(self, "bus", None), ReplayBus):
            d["mismatched_tx"] = self.bus.mismatched_tx
        return d


# --- serving side ------------------------------------------------------------------------------


class CanNode:
    """Serves one component as a CAN node (lockstep, or free-running at ``rate``)."""

    def __init__(self, host: HostedComponent, layout: CanLayout, bus, parameters=None, start_time=0.0,
                 stop_time=150.0, free_running=False, rate=100.0, lease=10.0):
        self.host, self.layout, self.bus = host, layout, bus
        self.parameters = dict(parameters or {})
        self.start_time, self.stop_time = start_time, stop_time
        self.free_running, self.rate = free_running, rate
        self.inputs = [0.0] * len(layout.inputs)
        self.in_counters = [-1] * layout.in_frames()
        self.counters = host.counters
        self.last = None  # (counter, step, command, frames) of the last answer
        self.lease = lease
        self._last_seen = 0.0
        self._stop = threading.Event()
        self._t0 = start_time

    def _setup(self):
        lay = self.layout
        return self.host.setup(self._t0, self.stop_time, self.parameters, [s.variable for s in lay.inputs],
                               [s.variable for s in lay.outputs])

    def _frames(self, outputs, counter, step, status=0):
        lay = self.layout
        out = [(lay.base_id + OUT_OFF + j, d) for j, d in enumerate(encode_values(lay.outputs, outputs, counter))]
        if lay.flags:
            vals = self.host.component.get_extra([s.variable for s in lay.flags])
            bits = sum(int(bool(v)) << i for i, v in enumerate(vals))
            out.append((lay.flags_id, bits.to_bytes(8, "little")))
        out.append((lay.status_id, status_frame(status, counter, step)))
        return out

    def _send_all(self, frames):
        for arb, data in frames:
            self.bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
            self.counters.add("sent")

    def handle(self, msg) -> None:
        lay = self.layout
        arb = msg.arbitration_id
        if msg.is_extended_id or not (lay.base_id <= arb < lay.base_id + BLOCK):
            return
        off = arb - lay.base_id
        if off >= OUT_OFF and off != CONTROL_OFF:
            if off not in (FLAGS_OFF, STATUS_OFF) and off >= OUT_OFF + lay.out_frames():
                self.counters.add("unexpected_key")
            return  # our own answers (or unknown ids in our block)
        if msg.dlc != 8 or len(msg.data) != 8:
            self.counters.add("malformed")
            return
        data = bytes(msg.data)
        if off < OUT_OFF:
            j = off - IN_OFF
            if j >= lay.in_frames():
                self.counters.add("unexpected_key")
                return
            try:
                vals, c = decode_frame(lay.inputs, j, data)
            except ValueError:
                self.counters.add("out_of_range")
                return
            self.inputs[2 * j: 2 * j + len(vals)] = vals
            self.in_counters[j] = c
            self.counters.add("received")
            return
        command, counter, step, dt_raw = struct.unpack("<BBIH", data)
        dt = dt_raw / 1e4
        in_run = self.host.ready and time.monotonic() - self._last_seen < self.lease
        try:
            if command == TERMINATE:
                if in_run and self.last is not None and counter == (self.last[0] + 1) & 0xFF:
                    self.host.terminate()
                    self.last = None
                else:
                    self.counters.add("out_of_order")
                return
            if command == RESET:
                if in_run:  # a run is going on: only its own master's next exchange is honoured
                    self.counters.add("foreign")
                    return
                out = self._setup()
                self._last_seen = time.monotonic()
                self.last = (counter, step, command, self._frames(out, counter, step))
                self._send_all(self.last[3])
                return
            if command not in (EVAL, STEP):
                self.counters.add("malformed")
                return
            if self.last is not None and self.last[:3] == (counter, step, command):
                self.counters.add("duplicate")
                self._send_all(self.last[3])
                return
            if not self.host.ready or self.last is None or counter != (self.last[0] + 1) & 0xFF:
                self.counters.add("out_of_order")  # not the next exchange of the run: ignored
                return
            self._last_seen = time.monotonic()
            if any(c != counter for c in self.in_counters):
                self.counters.add("stale")  # an input frame of this step is missing: answer an error
                self._send_all([(lay.status_id, status_frame(1, counter, step))])
                return
            t = self._t0 + step * (dt if command == STEP else self._dt)
            if command == STEP:
                self._dt = dt
                out = self.host.step(step, step, t, dt, list(self.inputs))
            else:
                t = self._t0 + step * getattr(self, "_dt", 0.0)
                out = self.host.evaluate(step, step, t, list(self.inputs))
            frames = self._frames(out, counter, step)
        except Exception:
            logger.exception("CAN node %s failed", self.host.name)
            frames = [(lay.status_id, status_frame(1, counter, step))]
        self.last = (counter, step, command, frames)
        self._send_all(frames)

    def run_free(self):
        """Free-running: step at ``rate`` on the wall clock, send outputs cyclically."""
        self._setup()
        dt, k = 1.0 / self.rate, 0
        wall0 = time.perf_counter()
        while not self._stop.is_set():
            out = self.host.step(k, k, self._t0 + k * dt, dt, list(self.inputs))
            self._send_all(self._frames(out, k, k)[:-1])
            k += 1
            delay = wall0 + k * dt - time.perf_counter()
            if delay > 0:
                self._stop.wait(delay)

    _dt = 0.0


class CanServer:
    """Hosts CanNodes on one bus; one receive thread dispatches frames by id."""

    def __init__(self, nodes: list, bus):
        self.nodes, self.bus = nodes, bus
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._rx, daemon=True, name="can rx")]
        for n in nodes:
            if n.free_running:
                self._threads.append(threading.Thread(target=n.run_free, daemon=True, name="can free-running"))
        for th in self._threads:
            th.start()

    def _rx(self):
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(timeout=0.1)
            except Exception:
                if self._stop.is_set():
                    return
                logger.exception("CAN receive failed")
                continue
            if msg is None:
                continue
            for n in self.nodes:
                try:
                    n.handle(msg)
                except Exception:  # a bad frame never kills the node
                    logger.exception("CAN node %s: frame %s", n.host.name, msg)

    def close(self):
        self._stop.set()
        for n in self.nodes:
            n._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)
        for n in self.nodes:
            n.host.terminate()
        self.bus.shutdown()


def serve_can(hosts: dict, args, plans: dict | None = None) -> CanServer:
    """`formation serve --can`: the instances as CAN nodes on --interface/--channel, id blocks
    0x100, 0x180, ... in the order given (the master's default for its CAN components)."""
    bus = open_bus(args.interface, args.channel)
    nodes = []
    plans = plans or {}
    for i, (name, comp) in enumerate(hosts.items()):
        base = default_base_id(i)
        params, ins, outs = plans.get(name, ({}, None, None))
        if args.dbc:
            layout = layout_from_dbc(args.dbc, comp.variables)
        elif args.signals == "used":
            if name not in plans:
                raise BridgeError("serve --can --signals used needs --scenario")
            layout = layout_for(comp.variables, base, ins, outs)
        else:
            layout = layout_for(comp.variables, base)
        nodes.append(CanNode(HostedComponent(name, comp), layout, bus, parameters=params,
                             free_running=args.free_running, rate=args.rate))
        print(f"serving {name} as CAN node, ids 0x{layout.base_id:03x}-0x{layout.base_id + BLOCK - 1:03x} on "
              f"{args.interface}:{args.channel}", flush=True)
    return CanServer(nodes, bus)


def default_base_id(index: int) -> int:
    """The id block of the ``index``-th CAN component of a system (0x100, 0x180, ...): the
    master's default and `formation serve --can`'s, in the order given."""
    return 0x100 + BLOCK * index


@dataclass(frozen=True)
class CanOptions:
    """``[remote."<component>"]`` with ``transport = "can"``."""

    interface: str = checks.opt("socketcan", checks.text_value)  # python-can interface name
    channel: str = checks.opt("vcan0", checks.text_value)
    base_id: int | None = checks.opt(None, checks.can_base_id)  # default: 0x100 + 0x80 per CAN component
    mode: str = checks.opt("lockstep", checks.one_of("lockstep", "free-running"))
    timeout: float = checks.opt(0.5, checks.positive(3600.0))  # [s] deadline of one exchange
    dbc: str | None = checks.opt(None, checks.text_value)  # a DBC to use instead of the generated layout
    signals: str = checks.opt("all", checks.one_of("all", "used"))
    record: str | None = checks.opt(None, checks.text_value)  # python-can log of the run's frames
    replay: str | None = checks.opt(None, checks.text_value)  # a recorded log: no node needed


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
