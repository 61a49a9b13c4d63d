"""ODrive motor drivers on the bus: a robot whose two wheel actuators speak CANSimple.

:class:`ODriveWheels` stands in for a ``RobotPlant`` (same variables, plus the feedback's age
``drive.age_r``/``drive.age_l``; the kinematics, gear, direction and torque limit of
:class:`bridges.wheelbase.WheelBase`).

Every frame goes through ODrive's own DBC (:mod:`.cansimple`). The sequence is the one
ODrive's CAN guide gives:

- start-up: both drives heard (a heartbeat) within ``start_timeout``; firmware 0.6: Get_Version
  checked against the endpoint ids in use, the heartbeat and encoder rates read, the axis
  watchdog set (``watchdog_timeout``) and read back over endpoint access (RxSdo/TxSdo);
  firmware 0.5.6 has no endpoint access: one line says the watchdog is set over USB; then per
  axis Clear_Errors, Set_Controller_Mode (TORQUE_CONTROL, PASSTHROUGH), Set_Input_Torque 0,
  Set_Axis_State CLOSED_LOOP_CONTROL; both heartbeats must report closed loop and no error
  within ``timeout``, else the run stops with one error naming the node, the wheel, its state
  and its axis error;
- each step: Set_Input_Torque to both axes (which feeds their watchdogs); then the newest
  encoder estimate of each drive: everything received is read (the queue drained), the newest
  sample kept and its age checked (:class:`bridges.wheelbase.Feedback`: ``max_age``,
  ``stale_steps``, heartbeat silence, bus-off). With ``encoder = "request"`` an RTR
  Get_Encoder_Estimates is sent and its answer waited for; with ``lockstep = true`` (the
  project's lockstep simulated pair) each step waits for one estimate per drive. A heartbeat
  with an axis error or a state other than closed loop stops the run with that error;
- at the end, on a failure and on Ctrl-C/SIGTERM (the master terminates its components):
  Set_Input_Torque 0 and Set_Axis_State IDLE to both axes, then the watchdog settings found at
  start-up written back.

If the master dies (SIGKILL, power), Set_Input_Torque stops and each drive's watchdog puts its
axis IDLE within ``watchdog_timeout``.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

from bridges import options
from cosim_core import checks
from cosim_core.component import describe_fmu
from cosim_core.transports import Transport, parse_options

from ..can import open_bus
from ..can.buses import RecordingBus, ReplayBus, claim_ids, release_ids
from ..common import START_TIMEOUT, BridgeError, BridgeProtocolError, BridgeTimeout, never_answered
from ..wheelbase import AGES, Feedback, WheelBase
from . import endpoints as ep
from .cansimple import (
    CLEAR_ERRORS,
    CLOSED_LOOP,
    FIRMWARES,
    GET_ENCODER_ESTIMATES,
    GET_VERSION,
    HEARTBEAT,
    IDLE,
    PASSTHROUGH,
    RX_SDO,
    SET_AXIS_STATE,
    SET_CONTROLLER_MODE,
    SET_INPUT_TORQUE,
    TORQUE_CONTROL,
    TX_SDO,
    CanSimple,
    CanSimpleError,
)

logger = logging.getLogger(__name__)

class ODriveWheels(WheelBase):
    """A robot plant whose wheel motors are ODrives on a CAN bus (options:
    :class:`ODriveOptions`, from ``spec.remote`` unless given)."""

    def __init__(self, name: str, spec, system_name: str = "formation", bus=None, options=None):
        o = options or parse_options(spec.remote or {}, f"component '{name}'", BridgeError)[1]
        super().__init__(name, describe_fmu(spec.source)[1], o.node_ids, o.gear_ratio, o.direction, o.torque_limit,
                         o.stall_torque, o.stall_time)
        self.o = o
        self.sample_at = "lockstep" if o.lockstep or o.replay else o.sample_at
        self.guard = o.guard
        self.codec = CanSimple(o.firmware)
        try:
            self.endpoints = (ep.load(o.endpoints) if o.endpoints else ep.SHIPPED.get(o.firmware)) \
                if self.codec.has(RX_SDO) else None
        except ep.EndpointsError as exc:
            raise BridgeError(f"component '{name}': {exc}") from None
        self.restore: dict = {}  # node -> {endpoint: value found at start-up}
        self.replies: dict = {}  # (node, endpoint id) -> raw value of the last TxSdo
        self.versions: dict = {}  # node -> Get_Version signals
        self._arm_watchdog = False
        self.node_r, self.node_l = o.node_ids
        self.timeout = o.timeout
        self._claim = None if o.replay or bus is not None else (o.interface, o.channel)
        if self._claim:  # CANSimple: node id << 5 | command id
            claim_ids(*self._claim, name, self, [n << 5 | c for n in self.nodes for c in range(32)])
        try:
            if o.replay:
                bus, self.where = ReplayBus(o.replay), f"replay {o.replay}"
            else:
                self.where = f"{o.interface}:{o.channel}"
                bus = bus or open_bus(o.interface, o.channel, start_timeout=o.start_timeout, **dict(o.bus))
        except BaseException:
            if self._claim:
                release_ids(*self._claim, name)
            raise
        self.bus = RecordingBus(bus, o.record) if o.record else bus
        self.heartbeats = {n: 0 for n in self.nodes}
        self.state = {n: None for n in self.nodes}
        self.error = {n: 0 for n in self.nodes}
        self._armed = False  # the axes were asked to close the loop: the end brings them to IDLE
        self._closed = False

    # -- the bus -----------------------------------------------------------------------------
    def _send(self, node, command, remote=False, **signals):
        self.bus.send(self.codec.encode(node, command, remote=remote, **signals))
        self.counters.add("sent")

    def drive_name(self, node) -> str:
        return f"ODrive node {node} ({self.side[node]} wheel) on {self.where}"

    def _axis(self, node) -> str:
        return (f"ODrive node {node} ({self.side[node]} wheel) on {self.where}: state "
                f"{self.codec.state_name(self.state[node]) if self.state[node] is not None else 'unknown'}, "
                f"axis error {self.codec.error_names(self.error[node]) if self.error[node] else 'NONE'}")

    def _handle(self, msg, fresh: dict, running: bool):
        if msg.is_error_frame:
            self.feedback.error_frame(msg, self.where)
            return
        node = msg.arbitration_id >> 5
        if node not in self.nodes:
            return
        try:
            _, name, sig = self.codec.decode(msg)
        except CanSimpleError as exc:
            self.counters.add("malformed")
            logger.debug("%s: %s", self.name, exc)
            return
        if name == HEARTBEAT:
            self.heartbeats[node] += 1
            self.feedback.heartbeat(node, self.feedback.stamp(msg))
            self.state[node], self.error[node] = int(sig["Axis_State"]), int(sig["Axis_Error"])
            if running and (self.error[node] or self.state[node] != CLOSED_LOOP):
                raise BridgeProtocolError(self.name, self.t, f"{self._axis(node)} (the run stops)")
        elif name == GET_ENCODER_ESTIMATES and not msg.is_remote_frame:
            vel = float(sig["Vel_Estimate"])
            if not math.isfinite(vel):
                self.counters.add("malformed")
                return
            fresh[node] = self.wheel_speed(node, vel)
            self.feedback.sample(node, fresh[node], self.feedback.stamp(msg))
            self.counters.add("received")
        elif name == TX_SDO and not msg.is_remote_frame:
            self.replies[node, int(sig["Endpoint_ID"])] = int(sig["Value"])
        elif name == GET_VERSION and not msg.is_remote_frame:
            self.versions[node] = sig

    def _wait(self, done, what, fresh=None, running=True, limit=None):
        limit = self.timeout if limit is None else limit
        deadline = time.perf_counter() + limit
        fresh = fresh if fresh is not None else {}
        while not done():
            left = deadline - time.perf_counter()
            if left <= 0:
                raise BridgeTimeout(self.name, self.t, f"no {what} from ODrive nodes {self.node_r}, {self.node_l} "
                                                       f"on {self.where} within {limit:g} s")
            msg = self.bus.recv(timeout=left)
            if msg is not None:
                self._handle(msg, fresh, running)
        return fresh

    # -- the sequence ------------------------------------------------------------------------
    def _boot(self):
        """Both drives heard (a heartbeat each, which ODrive sends from boot on, every 100 ms by
        default) within ``start_timeout``: a drive still booting is waited for."""
        before = dict(self.heartbeats)
        try:
            self._wait(lambda: all(self.heartbeats[n] > before[n] for n in self.nodes), "heartbeat", running=False,
                       limit=self.o.start_timeout)
        except BridgeTimeout:
            silent = [n for n in self.nodes if self.heartbeats[n] == before[n]]
            names = " and ".join(f"{n} ({self.side[n]} wheel)" for n in silent)
            raise never_answered(self.name, self.t, "with a heartbeat", f"ODrive node{'s' * (len(silent) > 1)} "
                                 f"{names} on {self.where}", self.o.start_timeout,
                                 "powered, on this bus, with this node id?") from None

    def _read(self, node, path, fresh=None):
        key = (node, self.endpoints.id(path))
        self.replies.pop(key, None)
        self._send(node, RX_SDO, Opcode=ep.READ, Endpoint_ID=key[1], Reserved=0, Value=0)
        self._wait(lambda: key in self.replies, f"endpoint {path} (id {key[1]}) read", fresh=fresh, running=False)
        return self.endpoints.decode(path, self.replies[key])

    def _write(self, node, path, value):
        self._send(node, RX_SDO, Opcode=ep.WRITE, Endpoint_ID=self.endpoints.id(path), Reserved=0,
                   Value=self.endpoints.encode(path, value))

    def _configure(self):
        """Firmware 0.6: the version checked, the rates read, the watchdog set and read back."""
        o, eps = self.o, self.endpoints
        if o.watchdog_timeout <= 0:  # no endpoint access at all (a stand-in without it, say)
            logger.warning("%s: watchdog_timeout = 0: the drives' watchdogs are left as they are (a master that "
                           "dies leaves the last torque applied unless they are set)", self.name)
            self.hb_s = (o.heartbeat_rate_ms or 100) / 1000.0
            return
        if eps is None:
            if o.watchdog_timeout > 0:
                logger.warning("%s: ODrive firmware %s has no endpoint access over CAN: set axis.config.watchdog_"
                               "timeout and enable_watchdog over USB (odrivetool) and save, or a master that dies "
                               "leaves the last torque applied", self.name, o.firmware)
            self.hb_s = (o.heartbeat_rate_ms or 100) / 1000.0
            return
        for n in self.nodes:
            self._send(n, GET_VERSION, remote=True)
        self._wait(lambda: all(n in self.versions for n in self.nodes), "Get_Version answer", running=False)
        for n in self.nodes:
            v = self.versions[n]
            fw = f"{int(v['Fw_Version_Major'])}.{int(v['Fw_Version_Minor'])}.{int(v['Fw_Version_Revision'])}"
            hw = f"{int(v['Hw_Version_Major'])}.{int(v['Hw_Version_Minor'])}.{int(v['Hw_Version_Variant'])}"
            if (fw, hw) != (eps.fw_version, eps.hw_version):
                raise BridgeProtocolError(self.name, self.t, f"{self.drive_name(n)} runs firmware {fw} on hardware "
                                                             f"{hw}; the endpoint ids in use are of firmware "
                                                             f"{eps.fw_version} on hardware {eps.hw_version} "
                                                             f"({eps.source}): give option endpoints = the "
                                                             "flat_endpoints.json of that firmware")
        rates = {n: (self._read(n, ep.HEARTBEAT_RATE), self._read(n, ep.ENCODER_RATE)) for n in self.nodes}
        hb = max(r[0] for r in rates.values())
        self.hb_s = (o.heartbeat_rate_ms or hb) / 1000.0
        for n, (hbr, enc) in rates.items():
            if hbr == 0:
                logger.warning("%s: %s sends no heartbeat (heartbeat_msg_rate_ms = 0): a drive that falls silent "
                               "is not seen", self.name, self.drive_name(n))
            if o.encoder == "cyclic" and not o.lockstep and (enc == 0 or enc > 1000 * (o.max_age or 0.02)):
                logger.warning("%s: %s sends its estimates every %s ms (encoder_msg_rate_ms): set it at the loop "
                               "period or below", self.name, self.drive_name(n), enc or "never (0)")
        for n in self.nodes:
            self.restore[n] = {p: self._read(n, p) for p in (ep.WATCHDOG_TIMEOUT, ep.ENABLE_WATCHDOG)}
            self._write(n, ep.WATCHDOG_TIMEOUT, o.watchdog_timeout)
            if self.restore[n][ep.ENABLE_WATCHDOG]:  # enabled already: off until the run feeds it
                self._write(n, ep.ENABLE_WATCHDOG, False)
            got = self._read(n, ep.WATCHDOG_TIMEOUT)
            if abs(got - o.watchdog_timeout) > 1e-6 * max(1.0, o.watchdog_timeout):
                raise BridgeProtocolError(self.name, self.t, f"{self.drive_name(n)}: watchdog_timeout read back as "
                                                             f"{got:g} s, not as written ({o.watchdog_timeout:g} s)")
        self._arm_watchdog = bool(self.restore)

    def _enable_watchdog(self, fresh: dict):
        """The first step: the torque command just sent fed the watchdog; now it is enabled and
        read back (the master's setup of other components between closed loop and the first
        step is not fed: the watchdog starts with the run)."""
        self._arm_watchdog = False
        for n in self.nodes:
            self._write(n, ep.ENABLE_WATCHDOG, True)
        for n in self.nodes:
            if not self._read(n, ep.ENABLE_WATCHDOG, fresh):  # estimates arriving meanwhile count for the step
                raise BridgeProtocolError(self.name, self.t, f"{self.drive_name(n)}: enable_watchdog read back "
                                                             "false after it was written true")

    def _startup(self):
        self.feedback = Feedback(self, self.o.max_age, self.o.stale_steps, None,
                                 self.bus.now if isinstance(self.bus, ReplayBus) else time.time)
        self._boot()
        self._configure()
        self.feedback.heartbeat_s = self.hb_s
        clear = {"Identify": 0} if self.codec.by_name[CLEAR_ERRORS].signals else {}
        self._armed = True
        for node in self.nodes:  # both axes set up, with a zero input, before either closes the loop
            self._send(node, CLEAR_ERRORS, **clear)
            self._send(node, SET_CONTROLLER_MODE, Control_Mode=TORQUE_CONTROL, Input_Mode=PASSTHROUGH)
            self._send(node, SET_INPUT_TORQUE, Input_Torque=0.0)
        for node in self.nodes:
            self._send(node, SET_AXIS_STATE, Axis_Requested_State=CLOSED_LOOP)
        # the heartbeats after the request: both in closed loop, no error
        self.state = {n: None for n in self.nodes}

        def ready():
            return all(self.state[n] == CLOSED_LOOP and not self.error[n] for n in self.nodes)
        try:
            self._wait(ready, "closed-loop heartbeat", running=False)
        except BridgeTimeout:
            bad = next(n for n in self.nodes if not (self.state[n] == CLOSED_LOOP and not self.error[n]))
            raise BridgeProtocolError(self.name, self.t, f"{self._axis(bad)}: not in CLOSED_LOOP_CONTROL "
                                                         f"{self.timeout:g} s after it was requested (option "
                                                         "timeout: a drive that takes longer needs more)") from None
        self.feedback.reset()
        self._wall0 = None

    def _exchange(self, motor_torques):
        self._pace()
        for node in self.nodes:
            self._send(node, SET_INPUT_TORQUE, Input_Torque=motor_torques[node])
        fresh: dict = {}
        if self._arm_watchdog:
            self._enable_watchdog(fresh)
        if self.sample_at == "end":  # the torque acts for the period; what the drives send meanwhile is read
            while (left := self._end - time.perf_counter()) > 0:
                msg = self.bus.recv(timeout=left)
                if msg is not None:
                    self._handle(msg, fresh, True)
            fresh.clear()
        if self.o.encoder == "request":
            for node in self.nodes:
                self._send(node, GET_ENCODER_ESTIMATES, remote=True)
        if self.o.encoder == "request" or self.o.lockstep:  # one estimate per drive after this command
            self._wait(lambda: len(fresh) == 2, "encoder estimates", fresh)
        while (msg := self.bus.recv(timeout=0.0)) is not None:  # drained: the newest sample counts
            self._handle(msg, fresh, True)
        latest = self.feedback.latest
        if any(latest[n] is None for n in self.nodes):  # the first step: the first estimates
            self._wait(lambda: all(latest[n] is not None for n in self.nodes), "encoder estimates", fresh)
        carry = self.o.extrapolate and self.o.encoder == "cyclic" and self.sample_at != "lockstep"
        return {n: self.feedback.value(n, carry, self.lead if self.sample_at == "end" else 0.0) for n in self.nodes}

    def _pace(self):
        """Drives on their own clock need a run paced to the wall clock (``realtime = 1``): one
        warning when 100 steps went by in less than half their simulated time."""
        if self.o.lockstep or self.sample_at == "end":  # lockstep, or a step that lasts its period
            return
        if self._wall0 is None:
            self._wall0 = (time.perf_counter(), self.t)
        elif self._wall0[1] is not None and self.t - self._wall0[1] >= 1.0 - 1e-9:
            wall = time.perf_counter() - self._wall0[0]
            if wall < 0.5 * (self.t - self._wall0[1]):
                logger.warning("%s: %g s simulated in %.3g s of wall time: the drives run on their own clock; set "
                               "realtime = 1.0 in [run] (or lockstep = true for the lockstep simulated pair)",
                               self.name, self.t - self._wall0[1], wall)
            self._wall0 = (0.0, None)

    def terminate(self):
        """Zero torque and IDLE to both axes (whatever happened before), then the bus closes."""
        if self._closed:
            return
        self._closed = True
        if self._claim:
            release_ids(*self._claim, self.name)
        if self._armed:  # zero torque to both, then both IDLE
            for command, sig in ((SET_INPUT_TORQUE, {"Input_Torque": 0.0}),
                                 (SET_AXIS_STATE, {"Axis_Requested_State": IDLE})):
                for node in self.nodes:
                    try:
                        self._send(node, command, **sig)
                    except Exception:
                        logger.warning("%s: %s not sent to ODrive node %s", self.name, command, node, exc_info=True)
            for node, values in self.restore.items():  # the watchdog as found (the axis is IDLE now)
                for path in (ep.ENABLE_WATCHDOG, ep.WATCHDOG_TIMEOUT):
                    try:
                        self._write(node, path, values[path])
                    except Exception:
                        logger.warning("%s: %s not restored on ODrive node %s", self.name, path, node, exc_info=True)
        try:
            self.bus.shutdown()
        except Exception:
            logger.debug("bus shutdown failed", exc_info=True)

    def stats(self) -> dict:
        return {"transport": "odrive", "bus": self.where, "firmware": self.o.firmware,
                "heartbeats": dict(self.heartbeats), **self.counters.as_dict(),
                **(self.feedback.stats() if self.feedback else {}),
                **({"mismatched_tx": self.bus.mismatched_tx} if isinstance(self.bus, ReplayBus) else {})}


@dataclass(frozen=True)
class ODriveOptions:
    """``[remote."<robot>.plant"]`` with ``transport = "odrive"``: the plant's wheels are two
    ODrives speaking CANSimple (pairs are (right, left); one number applies to both)."""

    interface: str = checks.opt("socketcan", checks.text_value)
    channel: str = checks.opt("vcan0", checks.text_value)
    bus: tuple = checks.opt((), options.bus_kwargs)  # extra can.Bus keyword arguments
    node_ids: tuple = checks.opt((0, 1), options.node_ids)  # right, left
    timeout: float = checks.opt(0.5, checks.positive(3600.0))  # [s] each step, and closing the loop
    start_timeout: float = checks.opt(START_TIMEOUT, checks.positive(86400.0))  # [s] a drive still booting
    firmware: str = checks.opt("0.6.10", checks.one_of(*FIRMWARES))  # which of ODrive's DBCs
    encoder: str = checks.opt("cyclic", checks.one_of("cyclic", "request"))  # estimates sent or asked for
    lockstep: bool = checks.opt(False, checks.flag)  # drives that answer each torque command (the lockstep sim)
    sample_at: str = checks.opt("end", checks.one_of("end", "start"))  # feedback read at the end of the step
    guard: float = checks.opt(0.002, checks.real(0.0, 1.0))  # [s] "end": read this long before the period ends
    extrapolate: bool = checks.opt(True, checks.flag)  # cyclic estimates carried to the read time (their slope)
    max_age: float | None = checks.opt(None, checks.positive(60.0))  # [s] feedback older is stale (2 loop periods)
    stale_steps: int = checks.opt(10, checks.whole(1, 10 ** 9))  # stale steps in a row that stop the run
    heartbeat_rate_ms: int | None = checks.opt(None, checks.whole(1, 60000))  # the drives' (read from 0.6 drives)
    watchdog_timeout: float = checks.opt(0.2, checks.real(0.0, 60.0))  # [s] the axis watchdog (0: left alone)
    endpoints: str | None = checks.opt(None, checks.read_path)  # flat_endpoints.json of the drives' firmware
    stall_torque: float = checks.opt(0.05, checks.real(0.0, 1e6))  # [N m] plausibility: commanded at least this
    stall_time: float = checks.opt(2.0, checks.positive(1e6))  # [s] ... this long while the wheel stands: a warning
    gear_ratio: object = checks.opt(1.0, options.per_wheel(0.0, 1e6))  # motor turns per wheel turn
    direction: object = checks.opt(1, options.per_wheel_sign)  # +1, or -1 for a motor mounted reversed
    torque_limit: object = checks.opt(math.inf, options.per_wheel(0.0, math.inf))  # [N m] at the motor
    record: str | None = checks.opt(None, checks.written_path)  # python-can log of the run's frames
    replay: str | None = checks.opt(None, checks.read_path)  # a recorded log: no drive needed


TRANSPORT = Transport("odrive", ODriveOptions,
                      lambda name, spec, system_name, options, index: ODriveWheels(name, spec, system_name,
                                                                                   options=options),
                      description="a robot plant whose wheel motors are ODrives on CAN (CANSimple)", outputs=AGES)
