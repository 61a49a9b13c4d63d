"""The master side: a component on a CAN bus behind the component protocol."""

from __future__ import annotations

import collections
import logging
import math
import time

import can

from cosim_core.component import Component, describe_fmu
from cosim_core.transports import parse_options

from ..common import (
    BridgeError,
    BridgeProtocolError,
    BridgeTimeout,
    Counters,
    RemoteInputs,
    never_answered,
    retry_gaps,
)
from .buses import RecordingBus, ReplayBus, claim_ids, open_bus, release_ids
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
    control_frame,
    decode_frame,
    default_base_id,
    encode_values,
    exchange_crc,
    layout_for,
    read_status,
)

logger = logging.getLogger(__name__)

ECHO_WINDOW = 4  # frames per id this master recognises as its own echo (late echoes, udp_multicast)


# --- master side -------------------------------------------------------------------------------


class CanRemote(RemoteInputs, Component):
    """A component on a CAN bus, behind the same protocol as a local FMU (options:
    :class:`CanOptions`, from ``spec.remote`` unless given). The interface (variables) is the
    FMU's (``spec.source``)."""

    def __init__(self, name: str, spec, system_name: str = "formation", bus=None, options=None):
        o = options or parse_options(spec.remote or {}, f"component '{name}'", BridgeError)[1]
        self.name, self.mode, self.timeout, self.start_timeout = name, o.mode, o.timeout, o.start_timeout
        self.base_id = default_base_id(0) if o.base_id is None else o.base_id
        self.md, self.variables = describe_fmu(spec.source)
        self.dbc, self.signals = o.dbc, o.signals
        r = {"interface": o.interface, "channel": o.channel, "replay": o.replay, "record": o.record,
             "bus": dict(o.bus)}
        self.counters = Counters()
        self._sent: dict = {}
        self._answered: tuple = (-1, {})  # counter and frames of the last exchange answered
        self.where = f"{r.get('interface', 'socketcan')}:{r.get('channel', 'vcan0')}"
        self._claim = None if r.get("replay") or o.dbc or bus is not None else (o.interface, o.channel)
        if self._claim:
            claim_ids(*self._claim, name, self, range(self.base_id, self.base_id + BLOCK))
        try:
            self._open(bus, r, o)
        except BaseException:
            if self._claim:
                release_ids(*self._claim, name)
            raise
        self.t, self.k = 0.0, 0

    def _open(self, bus, r, o):
        if bus is not None:
            self.bus = bus
        elif r.get("replay"):
            self.bus = ReplayBus(r["replay"])
            self.where = f"replay {r['replay']}"
        else:
            self.bus = open_bus(r.get("interface", "socketcan"), r.get("channel", "vcan0"),
                                start_timeout=o.start_timeout, **r.get("bus", {}))
        if r.get("record"):
            self.bus = RecordingBus(self.bus, r["record"])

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
            self._exchange(RESET, 0, start_time, "reset", starting=True)
        else:
            self._latest = {}
            self._last_rx = time.perf_counter()
            self._first_outputs(start_time)
        return None

    def _first_outputs(self, t):
        """Free-running start-up: every output frame seen once (the node may still be booting:
        up to ``start_timeout``); from then on ``timeout`` applies."""
        deadline = time.perf_counter() + self.start_timeout
        while len(self._latest) < self.layout.out_frames():
            if time.perf_counter() > deadline:
                raise never_answered(self.name, t, f"with its output frames ({len(self._latest)}/"
                                     f"{self.layout.out_frames()} seen)", f"the node on {self.where}",
                                     self.start_timeout)
            self._drain(block=0.05)
        self._last_rx = time.perf_counter()

    def _send(self, arb, data):
        self.bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
        sent = self._sent.get(arb)
        if sent is None:
            sent = self._sent[arb] = collections.deque(maxlen=ECHO_WINDOW)
        sent.append(data)
        self.counters.add("sent")

    def _foreign(self, msg, t, what):
        """A master -> node frame we did not send (an echo of ours is identical and ignored).

        Echoes can arrive late: on udp_multicast the echo of an exchange's control frame was
        measured arriving after the node's answer, in the next exchange. So any of the last
        ECHO_WINDOW frames this master sent on that id counts as ours."""
        if bytes(msg.data) in self._sent.get(msg.arbitration_id, ()):
            return
        if msg.dlc != 8 or len(msg.data) != 8:
            self.counters.add("malformed")  # a node rejects these too: harmless
            return
        self.counters.add("foreign")
        raise BridgeProtocolError(self.name, t, f"{what}: frame 0x{msg.arbitration_id:03x} "
                                                f"[{bytes(msg.data).hex()}] on {self.where} was not sent by this "
                                                "master: another participant is driving the node; run stopped")

    def _exchange(self, command, step, t, what, starting=False):
        """One exchange: input frames and CONTROL out, the output frames and STATUS back within
        ``timeout``. ``starting``: the first exchange of a run, to a node that may still be
        booting: the same frames (same counter) go out again (:func:`retry_gaps`) until it
        answers or ``start_timeout`` passes; its answers to those repeats count as duplicates."""
        lay = self.layout
        self.xseq += 1
        counter = self.xseq & 0xFF
        for i, v in zip(self.in_pos, self.in_values):
            self.frame_values[i] = v
        try:
            frames = encode_values(lay.inputs, self.frame_values, counter)
        except ValueError as exc:
            raise BridgeProtocolError(self.name, t, f"{what}: input out of the DBC range: {exc}") from None
        dt = self.h if command in (STEP, EVAL_STEP) else 0.0
        out = [(lay.base_id + IN_OFF + j, data) for j, data in enumerate(frames)]
        out.append((lay.control_id, control_frame(command, counter, step, dt)))
        for arb, data in out:
            self._send(arb, data)
        self._sent_data, self._flags_raw = [data for _, data in out], None  # what the STATUS's CRC-8 covers
        got, accepted = set(), {}
        now = time.perf_counter()
        deadline = now + (max(self.start_timeout, self.timeout) if starting else self.timeout)
        gaps = retry_gaps()
        resend = now + next(gaps) if starting else math.inf
        while True:
            now = time.perf_counter()
            if now >= deadline:
                if starting and not got:
                    raise never_answered(self.name, t, what, f"the node on {self.where}", self.start_timeout)
                raise BridgeTimeout(self.name, t, f"no answer to {what} (step {step}) on {self.where} within "
                                                  f"{self.timeout:g} s ({len(got)}/{lay.out_frames()} output frames)")
            if now >= resend:
                if got:  # it answers: from now on the exchange deadline holds
                    deadline, resend = min(deadline, now + self.timeout), math.inf
                else:
                    for arb, data in out:
                        self._send(arb, data)
                    self.counters.add("resent")
                    resend = now + next(gaps)
            msg = self.bus.recv(timeout=max(0.0, min(deadline, resend) - now))
            if msg is not None and self._take(msg, counter, step, t, what, got, accepted):
                self.counters.add("received")
                self._answered = (counter, accepted)
                return

    def _take(self, msg, counter, step, t, what, got, accepted) -> bool:
        """One received frame of exchange ``counter``; True once its STATUS completes it."""
        lay = self.layout
        arb, n_out = msg.arbitration_id, lay.out_frames()
        if msg.is_extended_id or not (lay.base_id <= arb < lay.base_id + BLOCK):
            return False  # someone else's traffic
        off = arb - lay.base_id
        if off < OUT_OFF or off == CONTROL_OFF:
            self._foreign(msg, t, what)  # master -> node direction: only ours (echoed) may appear
            return False
        if off >= OUT_OFF + n_out and off not in (FLAGS_OFF, STATUS_OFF):
            self.counters.add("unexpected_key")
            return False
        if msg.dlc != 8 or len(msg.data) != 8:
            self.counters.add("malformed")
            return False
        data = bytes(msg.data)
        if off == STATUS_OFF:
            status, c, s_step, crc_in, crc_out = read_status(data)
            if c != counter or s_step != (step & 0xFFFFFFFF):
                self._stale(arb, data, c, t, what)
                return False
            self._same_answer(arb, data, accepted, counter, t, what)
            if crc_in != exchange_crc(self._sent_data):
                self._corrupt(t, what, "the input frames and CONTROL the node received differ from those sent")
            if status != 0:
                raise BridgeProtocolError(self.name, t, f"{what}: the node reported an error (status {status})")
            if len(got) < n_out:
                raise BridgeProtocolError(self.name, t, f"{what}: status before {n_out - len(got)} of "
                                                        f"{n_out} output frames (frames lost)")
            answered = [accepted[lay.base_id + OUT_OFF + j] for j in range(n_out)]
            if crc_out != exchange_crc([*answered, *([self._flags_raw] if lay.flags else []), data[:6]]):
                self._corrupt(t, what, "the output frames received differ from those the node sent")
            return True
        if off == FLAGS_OFF:
            self._flags_raw = data
            bits = int.from_bytes(data, "little")
            self.flag_values = [float((bits >> i) & 1) for i in range(len(lay.flags))]
            return False
        j = off - OUT_OFF
        try:
            vals, c = decode_frame(lay.outputs, j, data)
        except ValueError:
            self.counters.add("out_of_range")
            return False
        if c != counter:
            self._stale(arb, data, c, t, what)
            return False
        if j in got:
            self.counters.add("duplicate")
        self._same_answer(arb, data, accepted, counter, t, what)
        got.add(j)
        self.all_out[2 * j: 2 * j + len(vals)] = vals
        return False

    def _corrupt(self, t, what, which):
        self.counters.add("corrupt")
        raise BridgeProtocolError(self.name, t, f"{what}: CAN link {self.where}: STATUS CRC-8 check failed: {which} "
                                                "(a frame changed on the way); run stopped")

    # CAN frames have no sender: a participant answering for the node shows as a second,
    # different answer to one exchange (in it, or late, after the master moved on)
    def _same_answer(self, arb, data, accepted, counter, t, what):
        if accepted.setdefault(arb, data) != data:
            self._conflict(arb, counter, accepted[arb], data, t, what)

    def _stale(self, arb, data, c, t, what):
        last_counter, last = self._answered
        if c == last_counter and last.get(arb, data) != data:
            self._conflict(arb, c, last[arb], data, t, what)
        if c == last_counter and arb in last:  # the last answer again (a RESET sent again at start-up)
            self.counters.add("duplicate")
            return
        self.counters.add("stale")

    def _conflict(self, arb, counter, first, second, t, what):
        self.counters.add("foreign")
        raise BridgeProtocolError(self.name, t, f"{what}: two different answers on 0x{arb:03x} to exchange {counter} "
                                                f"([{first.hex()}] and [{second.hex()}]) on {self.where}: another "
                                                "participant answers for the node; run stopped")

    # one exchange per step: the node answers the evaluation at t and then steps; the outputs
    # after the step come with the next exchange (the master reads them there: deferred)
    deferred_step = True

    @property
    def fusable(self) -> bool:
        return self.mode == "lockstep"

    def eval_step(self, t, h, extra=None):
        self.t, self.h = t, h
        self._exchange(EVAL_STEP, self.k, t, "evaluate and step")
        self._dirty = False
        self.k += 1
        return [self.all_out[p] for p in self.out_pos], None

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
        self._drain()
        now = time.perf_counter()
        if len(self._latest) < lay.out_frames() or min(v[1] for v in self._latest.values()) < now - self.timeout:
            oldest = min((v[1] for v in self._latest.values()), default=self._last_rx)
            if now - oldest > self.timeout:
                raise BridgeTimeout(self.name, t, f"no output frames on {self.where} for {now - oldest:.3g} s")

    def _drain(self, block=0.0):
        """Free-running: take every output frame received (waiting up to ``block`` s for the first)."""
        lay = self.layout
        wait = block
        while True:
            msg = self.bus.recv(timeout=wait)
            if msg is None:
                return
            wait = 0.0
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

    def get_extra(self, names):
        flags = [s.variable for s in self.layout.flags]
        return [self.flag_values[flags.index(n)] if n in flags else math.nan for n in names]

    def terminate(self):
        if getattr(self, "_claim", None):
            release_ids(*self._claim, self.name)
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
        d = {"transport": "can", "mode": self.mode, "bus": self.where, "exchanges": self.xseq + 1,
             **self.counters.as_dict()}
        if isinstance(getattr(self, "bus", None), ReplayBus):
            d["mismatched_tx"], d["skipped_repeats"] = self.bus.mismatched_tx, self.bus.skipped_repeats
        return d
