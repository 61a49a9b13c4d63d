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

import canopen

from orchestrator.core import checks
from orchestrator.core.component import describe_fmu
from orchestrator.core.transports import Transport, parse_options

from ..can import open_bus
from ..can.buses import claim_ids, release_ids
from ..common import START_TIMEOUT, BridgeError, BridgeProtocolError, BridgeTimeout, never_answered
from ..wheelbase import WheelBase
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
CST = 10  # modes of operation: cyclic synchronous torque
COB_FUNCTIONS = (0x080, 0x180, 0x200, 0x280, 0x300, 0x380, 0x400, 0x480, 0x500, 0x580, 0x600, 0x700)  # + node id


class _Quiet(logging.Filter):
    """Drops canopen's report of an SDO transfer that timed out (start-up polls a booting drive)."""

    def filter(self, record) -> bool:
        return "aborted by client" not in record.getMessage()


class CiA402Wheels(WheelBase):
    """The plant on two CiA 402 drives (options: :class:`CiA402Options`)."""

    def __init__(self, name: str, spec, system_name: str = "formation", bus=None, options=None):
        o = options or parse_options(spec.remote or {}, f"component '{name}'", BridgeError)[1]
        super().__init__(name, describe_fmu(spec.source)[1], o.node_ids, o.gear_ratio, o.direction, o.torque_limit)
        self.o, self.timeout = o, o.timeout
        self.where = f"{o.interface}:{o.channel}"
        # CiA 301's predefined connection set: EMCY, PDOs, SDO, NMT error control of each node
        self._claim = None if bus is not None else (o.interface, o.channel)
        if self._claim:
            claim_ids(*self._claim, name, self, [f + n for n in self.nodes for f in COB_FUNCTIONS])
        try:
            bus = bus or open_bus(o.interface, o.channel, start_timeout=o.start_timeout, **dict(o.bus))
        except BaseException:
            if self._claim:
                release_ids(*self._claim, name)
            raise
        self.network = canopen.Network(bus)
        self.network.connect()
        eds = str(o.eds or EDS)
        self.drives = {n: self.network.add_node(n, eds) for n in self.nodes}
        self._fresh: dict = {}
        self._got = threading.Event()
        self._armed = self._closed = False
        for n, d in self.drives.items():
            d.tpdo.read(from_od=True)
            d.rpdo.read(from_od=True)
            d.tpdo[1].add_callback(lambda m, n=n: self._on_tpdo(n, m))

    def _on_tpdo(self, node, pdo_map):
        self._fresh[node] = (pdo_map["Statusword"].raw, pdo_map["Velocity actual value"].raw)
        if len(self._fresh) == len(self.nodes):
            self._got.set()

    def _drive(self, node, state=None) -> str:
        d = self.drives[node]
        try:
            code = f"0x{d.sdo[0x603F].raw:04x}"
        except Exception:
            code = "unknown"
        state = state or decode_status(d.sdo[0x6041].raw)
        return f"CiA 402 node {node} ({self.side[node]} wheel) on {self.where}: {state}, error code {code}"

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

    def _startup(self):
        self._boot()
        self._armed = True
        try:
            for n, d in self.drives.items():
                d.nmt.state = "PRE-OPERATIONAL"
                d.sdo[0x6060].raw = CST
                if d.sdo[0x6061].raw != CST:
                    raise BridgeProtocolError(self.name, self.t, f"{self._drive(n)}: cyclic synchronous torque "
                                                                 "(6060 = 10) not accepted")
                d.sdo[0x6071].raw = 0
                self.rated = {**getattr(self, "rated", {}), n: d.sdo[0x6076].raw / 1000.0}  # N m
                inc = d.sdo[0x608F][1].raw / d.sdo[0x608F][2].raw
                self.increments = {**getattr(self, "increments", {}), n: inc}
                if decode_status(d.sdo[0x6041].raw) == FAULT:
                    d.sdo[0x6040].raw = FAULT_RESET
                    self._to(n, DISABLE_VOLTAGE, SWITCH_ON_DISABLED)
            for word, want in ((SHUTDOWN, READY), (SWITCH_ON, SWITCHED_ON), (ENABLE_OPERATION, OPERATION_ENABLED)):
                for n in self.nodes:
                    self._to(n, word, want)
            for d in self.drives.values():
                d.nmt.state = "OPERATIONAL"
        except canopen.SdoCommunicationError as exc:
            raise BridgeTimeout(self.name, self.t, f"CiA 402 drives {self.nodes} on {self.where}: {exc}") from None

    def _exchange(self, motor_torques):
        self._fresh.clear()
        self._got.clear()
        for n, d in self.drives.items():
            pm = motor_torques[n] / self.rated[n] * 1000.0
            if abs(pm) > 32767:
                self.counters.add("saturated")
                pm = math.copysign(32767, pm)
            d.rpdo[1]["Controlword"].raw = ENABLE_OPERATION
            d.rpdo[1]["Target torque"].raw = int(round(pm))
            d.rpdo[1].transmit()
            self.counters.add("sent")
        self.network.sync.transmit()
        if not self._got.wait(self.timeout):
            raise BridgeTimeout(self.name, self.t, f"no TPDO from CiA 402 drives {self.nodes} on {self.where} "
                                                   f"within {self.timeout:g} s of SYNC")
        out = {}
        for n, (sw, vel) in self._fresh.items():
            state = decode_status(sw)
            if state != OPERATION_ENABLED:
                raise BridgeProtocolError(self.name, self.t, f"{self._drive(n, state)} (the run stops)")
            out[n] = self.wheel_speed(n, vel / self.increments[n])
            self.counters.add("received")
        return out

    def terminate(self):
        """Target torque 0 and disable voltage (a faulted drive reset first) to both drives, NMT
        pre-operational, then the bus closes: both end in Switch On Disabled."""
        if self._closed:
            return
        self._closed = True
        if self._claim:
            release_ids(*self._claim, self.name)
        if self._armed:
            for n, d in self.drives.items():
                try:
                    if decode_status(d.sdo[0x6041].raw) == FAULT:  # a faulted drive is reset, then disabled
                        d.sdo[0x6040].raw = FAULT_RESET
                except Exception:
                    logger.warning("%s: fault reset not done on CiA 402 node %s", self.name, n, exc_info=True)
                for what, obj, attr, value in (("target torque 0", d.sdo[0x6071], "raw", 0),
                                               ("disable voltage", d.sdo[0x6040], "raw", DISABLE_VOLTAGE),
                                               ("NMT pre-operational", d.nmt, "state", "PRE-OPERATIONAL")):
                    try:
                        setattr(obj, attr, value)
                    except Exception:
                        logger.warning("%s: %s not done on CiA 402 node %s", self.name, what, n, exc_info=True)
        try:
            self.network.disconnect()
        except Exception:
            logger.debug("bus shutdown failed", exc_info=True)

    def stats(self) -> dict:
        return {"transport": "cia402", "bus": self.where, **self.counters.as_dict(),
                "saturated": self.counters.saturated}


@dataclass(frozen=True)
class CiA402Options:
    """``[remote."<robot>.plant"]`` with ``transport = "cia402"``: the plant's wheels are two
    CiA 402 drives (pairs are (right, left); one number applies to both)."""

    interface: str = checks.opt("socketcan", checks.text_value)
    channel: str = checks.opt("vcan0", checks.text_value)
    bus: tuple = checks.opt((), checks.bus_kwargs)  # extra can.Bus keyword arguments
    node_ids: tuple = checks.opt((2, 3), checks.canopen_node_ids)  # right, left (CANopen node ids 1..127)
    timeout: float = checks.opt(0.5, checks.positive(3600.0))  # [s] each step and each state change
    start_timeout: float = checks.opt(START_TIMEOUT, checks.positive(86400.0))  # [s] a drive still booting
    eds: str | None = checks.opt(None, checks.text_value)  # the drives' EDS (default: the shipped one)
    gear_ratio: object = checks.opt(1.0, checks.per_wheel(0.0, 1e6))  # motor turns per wheel turn
    direction: object = checks.opt(1, checks.per_wheel_sign)
    torque_limit: object = checks.opt(math.inf, checks.per_wheel(0.0, math.inf))  # [N m] at the motor


TRANSPORT = Transport("cia402", CiA402Options,
                      lambda name, spec, system_name, options, index: CiA402Wheels(name, spec, system_name,
                                                                                   options=options),
                      description="a robot plant whose wheel motors are CiA 402 drives on CANopen")
