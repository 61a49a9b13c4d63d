"""The serving side: components as CAN nodes (lockstep or free-running), `formation serve --can`."""

from __future__ import annotations

import logging
import threading
import time

import can

from ..common import BridgeError, HostedComponent
from .buses import open_bus
from .dbc import layout_from_dbc
from .frames import (
    BLOCK,
    CONTROL_OFF,
    EVAL,
    EVAL_STEP,
    FLAGS_OFF,
    IN_OFF,
    OUT_OFF,
    RESET,
    STATUS_OFF,
    STEP,
    TERMINATE,
    CanLayout,
    decode_frame,
    default_base_id,
    encode_values,
    layout_for,
    read_control,
    status_frame,
)

logger = logging.getLogger(__name__)


# --- serving side ------------------------------------------------------------------------------


class CanNode(can.Listener):
    """Serves one component as a CAN node (lockstep, or free-running at ``rate``)."""

    def __init__(self, host: HostedComponent, layout: CanLayout, bus, parameters=None, start_time=0.0,
                 stop_time=150.0, free_running=False, rate=100.0, lease=10.0):
        self.host, self.layout, self.bus = host, layout, bus
        self.parameters = dict(parameters or {})
        self.start_time, self.stop_time = start_time, stop_time
        self.free_running, self.rate = free_running, rate
        self.inputs = [0.0] * len(layout.inputs)
        self.in_counters = [-1] * layout.in_frames()
        self.in_raw = [bytes(8)] * layout.in_frames()  # as received: the STATUS's CRC-8 covers them
        self.control_raw = bytes(8)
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

    def _frames(self, outputs, counter, step, status=0, flags=None):
        lay = self.layout
        out = [(lay.base_id + OUT_OFF + j, d) for j, d in enumerate(encode_values(lay.outputs, outputs, counter))]
        if lay.flags:
            vals = flags if flags is not None else self.host.component.get_extra([s.variable for s in lay.flags])
            bits = sum(int(bool(v)) << i for i, v in enumerate(vals))
            out.append((lay.flags_id, bits.to_bytes(8, "little")))
        out.append((lay.status_id, status_frame(status, counter, step, self._received(), [d for _, d in out])))
        return out

    def _received(self) -> list:
        return [*self.in_raw, self.control_raw]

    def _error(self, counter, step) -> list:
        return [(self.layout.status_id, status_frame(1, counter, step, self._received()))]

    def _send_all(self, frames):
        for arb, data in frames:
            self.bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
            self.counters.add("sent")

    def on_message_received(self, msg) -> None:
        """python-can Listener: every frame of the bus (a bad one never raises)."""
        try:
            self.handle(msg)
        except Exception:  # a bad frame never kills the node
            logger.exception("CAN node %s: frame %s", self.host.name, msg)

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
        if off < OUT_OFF:
            self._input(off - IN_OFF, bytes(msg.data))
        else:
            self.control_raw = bytes(msg.data)
            self._control(*read_control(self.control_raw))

    def _input(self, j, data):
        lay = self.layout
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
        self.in_raw[j] = data
        self.counters.add("received")

    def _control(self, command, counter, step, dt):
        in_run = self.host.ready and time.monotonic() - self._last_seen < self.lease
        if command == TERMINATE:
            if in_run and self.last is not None and counter == (self.last[0] + 1) & 0xFF:
                self.host.terminate()
                self.last = None
            else:
                self.counters.add("out_of_order")
            return
        if command == RESET:
            if in_run and self.last is not None and self.last[:3] == (counter, step, RESET):
                self.counters.add("duplicate")  # the master sends RESET again until it hears the answer
                self._send_all(self.last[3])
                return
            if in_run:  # a run is going on: only its own master's next exchange is honoured
                self.counters.add("foreign")
                return
            try:
                out = self._setup()
                frames = self._frames(out, counter, step)
            except Exception:
                logger.exception("CAN node %s: reset failed", self.host.name)
                frames = self._error(counter, step)
            self._last_seen = time.monotonic()
            self.last = (counter, step, command, frames)
            self._send_all(frames)
            return
        if command not in (EVAL, STEP, EVAL_STEP):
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
        frames = self._exchange(command, counter, step, dt)
        self.last = (counter, step, command, frames)
        self._send_all(frames)

    def _exchange(self, command, counter, step, dt):
        """The node's answer to an EVALUATE or STEP: output frames and STATUS (or an error)."""
        status_error = self._error(counter, step)
        if any(c != counter for c in self.in_counters):
            self.counters.add("stale")  # an input frame of this exchange is missing: answer an error
            return status_error
        try:
            if command == EVAL_STEP:  # the answer is the evaluation at t; the step follows it
                self._dt = dt
                names = [s.variable for s in self.layout.flags]
                now, _, flags = self.host.eval_step(step, step, self._t0 + step * dt, dt, list(self.inputs),
                                                    extra=names or None)
                return self._frames(now, counter, step, flags=flags)
            if command == STEP:
                self._dt = dt
                out = self.host.step(step, step, self._t0 + step * dt, dt, list(self.inputs))
            else:
                out = self.host.evaluate(step, step, self._t0 + step * self._dt, list(self.inputs))
            return self._frames(out, counter, step)
        except Exception:
            logger.exception("CAN node %s failed", self.host.name)
            return status_error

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
    """Hosts CanNodes on one bus: python-can's Notifier hands every frame to each node (a
    :class:`can.Listener`); free-running nodes step in threads of their own."""

    def __init__(self, nodes: list, bus):
        self.nodes, self.bus = nodes, bus
        self._threads = [threading.Thread(target=n.run_free, daemon=True, name="can free-running")
                         for n in nodes if n.free_running]
        for th in self._threads:
            th.start()
        self.notifier = can.Notifier(bus, list(nodes), timeout=0.1)

    def stats(self) -> dict:
        """The traffic counters of every node (printed by `formation serve` at exit)."""
        return {n.host.name: n.counters.as_dict() for n in self.nodes}

    def close(self):
        for n in self.nodes:
            n._stop.set()
        self.notifier.stop()
        for th in self._threads:
            th.join(timeout=2.0)
        for n in self.nodes:
            n.host.terminate()
        self.bus.shutdown()


def serve_can(hosts: dict, args, plans: dict | None = None) -> CanServer:
    """`formation serve --can`: the instances as CAN nodes on --interface/--channel, id blocks
    0x100, 0x180, ... in the order given (the master's default for its CAN components)."""
    plans = plans or {}
    layouts = {}  # every layout read before the bus is opened: a bad --dbc leaves no bus behind
    for i, (name, comp) in enumerate(hosts.items()):
        base = default_base_id(i)
        _, ins, outs = plans.get(name, ({}, None, None))
        if args.dbc:
            layouts[name] = layout_from_dbc(args.dbc, comp.variables)
        elif args.signals == "used":
            if name not in plans:
                raise BridgeError("serve --can --signals used needs --scenario")
            layouts[name] = layout_for(comp.variables, base, ins, outs)
        else:
            layouts[name] = layout_for(comp.variables, base)
    bus = open_bus(args.interface, args.channel)
    nodes = []
    for name, comp in hosts.items():
        layout = layouts[name]
        nodes.append(CanNode(HostedComponent(name, comp), layout, bus, parameters=plans.get(name, ({},))[0],
                             free_running=args.free_running, rate=args.rate))
        print(f"serving {name} as CAN node, ids 0x{layout.base_id:03x}-0x{layout.base_id + BLOCK - 1:03x} on "
              f"{args.interface}:{args.channel}", flush=True)
    return CanServer(nodes, bus)
