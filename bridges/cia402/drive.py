"""A robot plant whose two wheel motors are CiA 402 drives (the CANopen profile most industrial
motor drivers speak), through the ``canopen`` library and the drives' EDS.

- start-up, per drive: NMT pre-operational; modes of operation 6060 = 10 (cyclic synchronous
  torque), checked on 6061; target torque 0; the rated torque 6076 and the encoder
  resolution 608F read; a fault is reset; then the state machine through the controlword
  (shutdown 0x06, switch on 0x07, enable operation 0x0F), each step confirmed on the
  statusword within ``timeout``, else the run stops naming the node, its state and its error
  code 603F; then NMT operational;
- each step: RPDO1 (controlword 0x0F, target torque in per mille of 6076) to both drives, one
  SYNC; both TPDO1 (statusword, velocity actual value in increments/s, torque actual value)
  must come back; a statusword other than Operation Enabled stops the run with the state and
  error code;
- at the end, on a failure and on Ctrl-C/SIGTERM: target torque 0 and disable voltage (to
  Switch On Disabled), NMT pre-operational.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import can
import canopen

from bridges import options
from cosim_core import checks
from cosim_core.component import describe_fmu
from cosim_core.transports import Transport, parse_options

from ..can import open_bus
from ..can.buses import claim_ids, release_ids
from ..common import START_TIMEOUT, BridgeError, BridgeProtocolError, BridgeTimeout, never_answered
from ..wheelbase import AGES, Feedback, WheelBase, pair
from .configure import map_pdos, watch_master
from .objects import (
    COB_FUNCTIONS,
    CST,
    CST_BIT,
    MODE_BITS,
    MODE_NAMES,
    REQUIRED,
    TQ,
    TQ_BIT,
    emcy_name,
)
from .states import (
    DISABLE_VOLTAGE,
    ENABLE_OPERATION,
    FAULT,
    FAULT_RESET,
    OPERATION_ENABLED,
    READY,
    SHUTDOWN,
    SWITCH_ON,
    SWITCH_ON_DISABLED,
    SWITCHED_ON,
    decode_status,
)

logger = logging.getLogger(__name__)
EDS = Path(__file__).with_name("drive.eds")
class _Quiet(logging.Filter):
    """Drops canopen's report of an SDO transfer that timed out (start-up polls a booting drive)."""

    def filter(self, record) -> bool:
        return "aborted by client" not in record.getMessage()


class CiA402Wheels(WheelBase):
    """The plant on two CiA 402 drives (options: :class:`CiA402Options`)."""

    def __init__(self, name: str, spec, system_name: str = "formation", bus=None, options=None):
        o = options or parse_options(spec.remote or {}, f"component '{name}'", BridgeError)[1]
        super().__init__(name, describe_fmu(spec.source)[1], o.node_ids, o.gear_ratio, o.direction, o.torque_limit,
                         o.stall_torque, o.stall_time)
        self.o, self.timeout = o, o.timeout
        self.sample_at, self.guard = ("lockstep" if o.lockstep else o.sample_at), o.guard
        self.where = f"{o.interface}:{o.channel}"
        eds = str(o.eds or EDS)
        try:
            od = canopen.import_od(eds)
        except Exception as exc:
            raise BridgeError(f"component '{name}': {eds}: not a readable EDS ({str(exc).splitlines()[0]})") from None
        # CiA 301's predefined connection set: EMCY, PDOs, SDO, NMT error control of each node
        self._claim = None if bus is not None else (o.interface, o.channel)
        if self._claim:
            claim_ids(*self._claim, name, self, [f + n for n in self.nodes for f in COB_FUNCTIONS]
                      + [0x700 + o.master_node_id])
        try:
            bus = bus or open_bus(o.interface, o.channel, start_timeout=o.start_timeout, **dict(o.bus))
        except BaseException:
            if self._claim:
                release_ids(*self._claim, name)
            raise
        self.network = canopen.Network(bus)
        self.network.connect()
        self.network.notifier.add_listener(_ErrorFrames(self))
        self.drives = {n: self.network.add_node(n, od) for n in self.nodes}
        # lockstep (the in-process simulated pair, run flat out): its heartbeats are not watched
        watch = None if o.lockstep else (o.heartbeat_ms / 1000.0 or None)
        self.feedback = Feedback(self, o.max_age, o.stale_steps, watch)
        self._fresh: dict = {}
        self._got = threading.Event()
        self._armed = self._closed = False
        self.emcy: dict = {}  # node -> (code, register) of its last EMCY
        self.restore: dict = {}  # node -> {(index, sub): raw value found at start-up}
        self.mode = CST
        self.sync_latency: list = []  # [s] SYNC sent -> both TPDOs received
        self._hb_task = None
        for n, d in self.drives.items():
            d.emcy.add_callback(lambda e, n=n: self._on_emcy(n, e))
            d.nmt.add_heartbeat_callback(lambda state, n=n: self.feedback.heartbeat(n, time.time()))

    def drive_name(self, node) -> str:
        return f"CiA 402 node {node} ({self.side[node]} wheel) on {self.where}"

    def _on_emcy(self, node, e):
        self.emcy[node] = (e.code, e.register)
        if e.code and self._armed and self.feedback.fault is None:
            self.feedback.fault = BridgeProtocolError(self.name, self.t, f"{self._drive(node, sdo=False)} "
                                                                         "(EMCY: the run stops)")

    def _on_tpdo(self, node, pdo_map):
        self._fresh[node] = (pdo_map[0x6041].raw, pdo_map[0x606C].raw, pdo_map.timestamp or time.time())
        if len(self._fresh) == len(self.nodes):
            self._got.set()

    def _drive(self, node, state=None, sdo=True) -> str:
        d = self.drives[node]
        code = "unknown"
        if sdo:
            try:
                code = f"0x{d.sdo[0x603F].raw:04x}" if 0x603F in d.object_dictionary else "unknown (no 603F)"
                state = state or decode_status(d.sdo[0x6041].raw)
            except Exception:
                pass
        text = f"{self.drive_name(node)}: {state or 'state unknown'}, error code {code}"
        if node in self.emcy:
            c, reg = self.emcy[node]
            text += f", EMCY 0x{c:04x} ({emcy_name(c)}), error register 0x{reg:02x}"
        return text

    def _to(self, node, word, want):
        d = self.drives[node]
        d.sdo[0x6040].raw = word
        deadline = time.perf_counter() + self.timeout
        while True:
            state = decode_status(d.sdo[0x6041].raw)
            if state == want:
                return
            if time.perf_counter() > deadline:
                raise BridgeProtocolError(self.name, self.t, f"{self._drive(node, state)}: not {want} within "
                                                             f"{self.timeout:g} s of controlword 0x{word:04x} "
                                                             "(option timeout)")
            time.sleep(0.001)

    def _boot(self):
        """Each drive answers an SDO read of its device type (1000h) within ``start_timeout``:
        a drive still booting is waited for (whether or not it sends boot-up or heartbeats)."""
        deadline = time.perf_counter() + self.o.start_timeout
        sdo_log = logging.getLogger("canopen.sdo.client")  # logs every unanswered try as an ERROR
        quiet = _Quiet()
        sdo_log.addFilter(quiet)
        try:
            for n, d in self.drives.items():
                while True:
                    try:
                        d.sdo.upload(0x1000, 0)
                        break
                    except canopen.SdoCommunicationError:
                        if time.perf_counter() > deadline:
                            raise never_answered(self.name, self.t, "an SDO read of 1000h",
                                                 f"CiA 402 node {n} ({self.side[n]} wheel) on {self.where}",
                                                 self.o.start_timeout,
                                                 "powered, on this bus, with this node id?") from None
                    except canopen.SdoAbortedError:
                        break  # it answers (an abort is an answer)
        finally:
            sdo_log.removeFilter(quiet)

    def _refuse(self, node, what):
        raise BridgeProtocolError(self.name, self.t, f"{self.drive_name(node)}: {what}")

    def _mode(self, n, d) -> int:
        """6502 (supported drive modes) read before 6060: cyclic synchronous torque, else
        profile torque, else one line naming the modes the drive has."""
        if 0x6502 not in d.object_dictionary:
            return CST  # no 6502 to read: 6060 = 10 is written and checked on 6061
        try:
            bits = d.sdo[0x6502].raw
        except canopen.SdoAbortedError:
            return CST
        if bits & CST_BIT:
            return CST
        if bits & TQ_BIT:
            return TQ
        modes = ", ".join(name for bit, name in MODE_BITS if bits & bit) or "none"
        self._refuse(n, f"no torque mode: 6502 = 0x{bits:08x} says cyclic synchronous torque (10) and profile "
                        f"torque (4) are not supported; it has: {modes}")

    def _object(self, n, d, index, option, what):
        """A value read from ``index`` if the drive has it, else from ``option``, else refused."""
        given = self.o.__getattribute__(option)
        if given is not None:
            return dict(zip(self.nodes, pair(given)))[n], f"option {option}"
        if index not in d.object_dictionary:
            self._refuse(n, f"no {index:04X}h ({what}) in its EDS: give option {option}")
        return None, None

    def _startup(self):
        self._boot()
        o = self.o
        if o.heartbeat_timeout > 0:  # this master's heartbeat, from before the drives watch it
            period = o.heartbeat_timeout / 4.0
            self._hb_task = self.network.send_periodic(0x700 + o.master_node_id, [0x05], period)
        self._armed = True
        self.rated, self.increments = {}, {}
        try:
            for n, d in self.drives.items():
                missing = [f"{i:04X}h ({what})" for i, what in REQUIRED.items() if i not in d.object_dictionary]
                if missing:
                    self._refuse(n, f"no {', '.join(missing)} in its EDS: not a CiA 402 torque drive as this "
                                    "transport drives it")
                d.nmt.state = "PRE-OPERATIONAL"
                self.mode = self._mode(n, d)
                d.sdo[0x6060].raw = self.mode
                if d.sdo[0x6061].raw != self.mode:
                    self._refuse(n, f"{MODE_NAMES[self.mode]} (6060 = {self.mode}) not accepted (6061 reads "
                                    f"{d.sdo[0x6061].raw})")
                d.sdo[0x6071].raw = 0
                rated, src = self._object(n, d, 0x6076, "rated_torque", "motor rated torque")
                self.rated[n] = rated if rated is not None else d.sdo[0x6076].raw / 1000.0  # N m
                inc, src = self._object(n, d, 0x608F, "encoder_resolution", "position encoder resolution")
                self.increments[n] = inc if inc is not None else d.sdo[0x608F][1].raw / d.sdo[0x608F][2].raw
                map_pdos(self, n, d)
                watch_master(self, n, d)
                if decode_status(d.sdo[0x6041].raw) == FAULT:
                    d.sdo[0x6040].raw = FAULT_RESET
                    self._to(n, DISABLE_VOLTAGE, SWITCH_ON_DISABLED)
            for word, want in ((SHUTDOWN, READY), (SWITCH_ON, SWITCHED_ON), (ENABLE_OPERATION, OPERATION_ENABLED)):
                for n in self.nodes:
                    self._to(n, word, want)
            for d in self.drives.values():
                d.nmt.state = "OPERATIONAL"
        except canopen.SdoAbortedError as exc:
            raise BridgeProtocolError(self.name, self.t, f"CiA 402 drives {self.nodes} on {self.where}: SDO abort "
                                                         f"{exc}") from None
        except canopen.SdoCommunicationError as exc:
            raise BridgeTimeout(self.name, self.t, f"CiA 402 drives {self.nodes} on {self.where}: {exc}") from None
        self.feedback.reset()

    def _sync(self) -> dict:
        """One SYNC; both TPDOs (node -> statusword, velocity, receive time)."""
        self._fresh.clear()
        self._got.clear()
        sent = time.time()
        self.network.sync.transmit()
        deadline = time.perf_counter() + self.timeout
        while not self._got.wait(min(0.01, max(0.0, deadline - time.perf_counter()))):
            self.feedback.check_heartbeats(self.t)  # a silent drive is named within two heartbeat periods
            if self.feedback.fault is not None:
                raise self.feedback.fault
            if time.perf_counter() >= deadline:
                missing = [self.drive_name(n) for n in self.nodes if n not in self._fresh]
                raise BridgeTimeout(self.name, self.t, f"no TPDO from {' and '.join(missing)} within "
                                                       f"{self.timeout:g} s of SYNC")
        fresh = dict(self._fresh)
        self.sync_latency.append(max(0.0, max(ts for _, _, ts in fresh.values()) - sent))
        for n, (sw, _, _) in fresh.items():
            state = decode_status(sw)
            if state != OPERATION_ENABLED:
                raise BridgeProtocolError(self.name, self.t, f"{self._drive(n, state)} (the run stops)")
        return fresh

    def _exchange(self, motor_torques):
        for n, d in self.drives.items():
            pm = motor_torques[n] / self.rated[n] * 1000.0
            if abs(pm) > 32767:
                self.counters.add("saturated")
                pm = math.copysign(32767, pm)
            d.rpdo[1][0x6040].raw = ENABLE_OPERATION
            d.rpdo[1][0x6071].raw = int(round(pm))
            d.rpdo[1].transmit()
            self.counters.add("sent")
        fresh = self._sync()  # the targets latched (cyclic synchronous), the actual values of now
        if self.sample_at == "end":  # the torque acts for the period, then a second SYNC samples its effect
            for n, (_, vel, ts) in fresh.items():
                self.feedback.sample(n, self.wheel_speed(n, vel / self.increments[n]), ts)
            time.sleep(max(0.0, self._end - time.perf_counter()))
            fresh = self._sync()
        for n, (_, vel, ts) in fresh.items():
            self.feedback.sample(n, self.wheel_speed(n, vel / self.increments[n]), ts)
            self.counters.add("received")
        carry = self.o.extrapolate and self.sample_at == "end"
        return {n: self.feedback.value(n, carry, self.lead) for n in self.nodes}

    def terminate(self):
        """Target torque 0 and disable voltage (a faulted drive reset first) to both drives, NMT
        pre-operational, the heartbeat consumer and 6007 as found, then the bus closes: both end
        in Switch On Disabled."""
        if self._closed:
            return
        self._closed = True
        if self._claim:
            release_ids(*self._claim, self.name)
        if self._armed:
            for n, d in self.drives.items():
                try:
                    if 0x6041 in d.object_dictionary and decode_status(d.sdo[0x6041].raw) == FAULT:  # reset, disabled
                        d.sdo[0x6040].raw = FAULT_RESET
                except Exception:
                    logger.warning("%s: fault reset not done on CiA 402 node %s", self.name, n, exc_info=True)
                od = d.object_dictionary
                steps = ([("target torque 0", d.sdo[0x6071], "raw", 0)] if 0x6071 in od else []) + \
                        ([("disable voltage", d.sdo[0x6040], "raw", DISABLE_VOLTAGE)] if 0x6040 in od else []) + \
                        [("NMT pre-operational", d.nmt, "state", "PRE-OPERATIONAL")]
                for (index, sub), value in self.restore.get(n, {}).items():
                    obj = d.sdo[index][sub] if sub else d.sdo[index]
                    steps.append((f"{index:04X}h sub {sub} restored", obj, "raw", value))
                for what, obj, attr, value in steps:
                    try:
                        setattr(obj, attr, value)
                    except Exception:
                        logger.warning("%s: %s not done on CiA 402 node %s", self.name, what, n, exc_info=True)
        if self._hb_task is not None:
            self._hb_task.stop()
        try:
            self.network.disconnect()
        except Exception:
            logger.debug("bus shutdown failed", exc_info=True)

    def stats(self) -> dict:
        out = {"transport": "cia402", "bus": self.where, "mode": MODE_NAMES.get(self.mode), **self.counters.as_dict(),
               **self.feedback.stats()}
        if self.sync_latency:
            s = sorted(self.sync_latency)
            out["sync_to_pdo_ms"] = {"p50": round(s[len(s) // 2] * 1e3, 3),
                                     "p99": round(s[min(len(s) - 1, int(0.99 * len(s)))] * 1e3, 3),
                                     "max": round(s[-1] * 1e3, 3)}
        return out


class _ErrorFrames(can.Listener):
    """CAN error frames on the drives' bus (canopen ignores them): counted; bus-off stops the run."""

    def __init__(self, owner):
        self.owner = owner

    def on_message_received(self, msg):
        if msg.is_error_frame:
            self.owner.feedback.error_frame(msg, self.owner.where)


@dataclass(frozen=True)
class CiA402Options:
    """``[remote."<robot>.plant"]`` with ``transport = "cia402"``: the plant's wheels are two
    CiA 402 drives (pairs are (right, left); one number applies to both)."""

    interface: str = checks.opt("socketcan", checks.text_value)
    channel: str = checks.opt("vcan0", checks.text_value)
    bus: tuple = checks.opt((), options.bus_kwargs)  # extra can.Bus keyword arguments
    node_ids: tuple = checks.opt((2, 3), options.canopen_node_ids)  # right, left (CANopen node ids 1..127)
    timeout: float = checks.opt(0.5, checks.positive(3600.0))  # [s] each step and each state change
    start_timeout: float = checks.opt(START_TIMEOUT, checks.positive(86400.0))  # [s] a drive still booting
    eds: str | None = checks.opt(None, checks.read_path)  # the drives' EDS (default: the shipped one)
    rated_torque: object = checks.opt(None, options.per_wheel(0.0, 1e6))  # [N m] for a drive without 6076
    encoder_resolution: object = checks.opt(None, options.per_wheel(0.0, 1e12))  # increments/rev, without 608F
    master_node_id: int = checks.opt(127, checks.whole(1, 127))  # the node id of this master's heartbeat
    heartbeat_timeout: float = checks.opt(0.2, checks.real(0.0, 60.0))  # [s] drives' consumer time (0: not set)
    on_master_loss: str = checks.opt("quick stop", checks.one_of("quick stop", "disable voltage", "fault"))
    heartbeat_ms: int = checks.opt(100, checks.whole(0, 60000))  # the drives' heartbeat (1017), watched
    max_age: float | None = checks.opt(None, checks.positive(60.0))  # [s] feedback older is stale (2 loop periods)
    stale_steps: int = checks.opt(10, checks.whole(1, 10 ** 9))
    stall_torque: float = checks.opt(0.05, checks.real(0.0, 1e6))  # [N m] plausibility (see ODrive)
    stall_time: float = checks.opt(2.0, checks.positive(1e6))
    sample_at: str = checks.opt("end", checks.one_of("end", "start"))  # "end": a second SYNC ends each step
    lockstep: bool = checks.opt(False, checks.flag)  # one SYNC per step, no wait (the lockstep simulated pair)
    extrapolate: bool = checks.opt(True, checks.flag)  # "end": carried to the next command along the slope
    guard: float = checks.opt(0.004, checks.real(0.0, 1.0))  # [s] "end": the second SYNC this long before the end
    gear_ratio: object = checks.opt(1.0, options.per_wheel(0.0, 1e6))  # motor turns per wheel turn
    direction: object = checks.opt(1, options.per_wheel_sign)
    torque_limit: object = checks.opt(math.inf, options.per_wheel(0.0, math.inf))  # [N m] at the motor


TRANSPORT = Transport("cia402", CiA402Options,
                      lambda name, spec, system_name, options, index: CiA402Wheels(name, spec, system_name,
                                                                                   options=options),
                      description="a robot plant whose wheel motors are CiA 402 drives on CANopen", outputs=AGES)
