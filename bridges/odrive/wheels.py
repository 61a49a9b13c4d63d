"""ODrive motor drivers on the bus: a robot whose two wheel actuators speak CANSimple.

:class:`ODriveWheels` stands in for a ``RobotPlant`` (same variables; the kinematics, gear,
direction and torque limit of :class:`bridges.wheelbase.WheelBase`).

Every frame goes through ODrive's own DBC (:mod:`.cansimple`). The sequence is the one
ODrive's CAN guide gives:

- start-up, per axis: Clear_Errors, Set_Controller_Mode (TORQUE_CONTROL, PASSTHROUGH),
  Set_Input_Torque 0, Set_Axis_State CLOSED_LOOP_CONTROL; then both heartbeats must report
  closed loop and no error within ``timeout``, else the run stops with one error naming the
  node, the wheel, its state and its axis error;
- each step: Set_Input_Torque to both axes (and, with ``encoder = "request"``, an RTR
  Get_Encoder_Estimates), then both estimates; a heartbeat with an axis error or a state
  other than closed loop stops the run with that error (configure the drives'
  ``heartbeat_rate_ms`` at the loop period to see it within the step);
- at the end, on a failure and on Ctrl-C/SIGTERM (the master terminates its components):
  Set_Input_Torque 0 and Set_Axis_State IDLE to both axes.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

from orchestrator.core import checks
from orchestrator.core.component import describe_fmu
from orchestrator.core.transports import Transport, parse_options

from ..can import open_bus
from ..can.buses import RecordingBus, ReplayBus, claim_ids, release_ids
from ..common import START_TIMEOUT, BridgeError, BridgeProtocolError, BridgeTimeout, never_answered
from ..wheelbase import WheelBase
from .cansimple import (
    CLEAR_ERRORS,
    CLOSED_LOOP,
    FIRMWARES,
    GET_ENCODER_ESTIMATES,
    HEARTBEAT,
    IDLE,
    PASSTHROUGH,
    SET_AXIS_STATE,
    SET_CONTROLLER_MODE,
    SET_INPUT_TORQUE,
    TORQUE_CONTROL,
    CanSimple,
    CanSimpleError,
)

logger = logging.getLogger(__name__)

class ODriveWheels(WheelBase):
    """A robot plant whose wheel motors are ODrives on a CAN bus (options:
    :class:`ODriveOptions`, from ``spec.remote`` unless given)."""

    def __init__(self, name: str, spec, system_name: str = "formation", bus=None, options=None):
        o = options or parse_options(spec.remote or {}, f"component '{name}'", BridgeError)[1]
        super().__init__(name, describe_fmu(spec.source)[1], o.node_ids, o.gear_ratio, o.direction, o.torque_limit)
        self.o = o
        self.codec = CanSimple(o.firmware)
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

    def _axis(self, node) -> str:
        return (f"ODrive node {node} ({self.side[node]} wheel) on {self.where}: state "
                f"{self.codec.state_name(self.state[node]) if self.state[node] is not None else 'unknown'}, "
                f"axis error {self.codec.error_names(self.error[node]) if self.error[node] else 'NONE'}")

    def _handle(self, msg, fresh: dict, running: bool):
        node = msg.arbitration_id >> 5
        if node not in self.nodes or msg.is_error_frame:
            return
        try:
            _, name, sig = self.codec.decode(msg)
        except CanSimpleError as exc:
            self.counters.add("malformed")
            logger.debug("%s: %s", self.name, exc)
            return
        if name == HEARTBEAT:
            self.heartbeats[node] += 1
            self.state[node], self.error[node] = int(sig["Axis_State"]), int(sig["Axis_Error"])
            if running and (self.error[node] or self.state[node] != CLOSED_LOOP):
                raise BridgeProtocolError(self.name, self.t, f"{self._axis(node)} (the run stops)")
        elif name == GET_ENCODER_ESTIMATES and not msg.is_remote_frame:
            vel = float(sig["Vel_Estimate"])
            if not math.isfinite(vel):
                self.counters.add("malformed")
                return
            fresh[node] = self.wheel_speed(node, vel)
            self.counters.add("received")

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

    def _startup(self):
        self._boot()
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

    def _exchange(self, motor_torques):
        for node in self.nodes:
            self._send(node, SET_INPUT_TORQUE, Input_Torque=motor_torques[node])
        if self.o.encoder == "request":
            for node in self.nodes:
                self._send(node, GET_ENCODER_ESTIMATES, remote=True)
        fresh: dict = {}
        return self._wait(lambda: len(fresh) == 2, "encoder estimates", fresh)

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
        try:
            self.bus.shutdown()
        except Exception:
            logger.debug("bus shutdown failed", exc_info=True)

    def stats(self) -> dict:
        return {"transport": "odrive", "bus": self.where, "firmware": self.o.firmware,
                "heartbeats": dict(self.heartbeats), **self.counters.as_dict(), "saturated": self.counters.saturated,
                **({"mismatched_tx": self.bus.mismatched_tx} if isinstance(self.bus, ReplayBus) else {})}


@dataclass(frozen=True)
class ODriveOptions:
    """``[remote."<robot>.plant"]`` with ``transport = "odrive"``: the plant's wheels are two
    ODrives speaking CANSimple (pairs are (right, left); one number applies to both)."""

    interface: str = checks.opt("socketcan", checks.text_value)
    channel: str = checks.opt("vcan0", checks.text_value)
    bus: tuple = checks.opt((), checks.bus_kwargs)  # extra can.Bus keyword arguments
    node_ids: tuple = checks.opt((0, 1), checks.node_ids)  # right, left
    timeout: float = checks.opt(0.5, checks.positive(3600.0))  # [s] each step, and closing the loop
    start_timeout: float = checks.opt(START_TIMEOUT, checks.positive(86400.0))  # [s] a drive still booting
    firmware: str = checks.opt("0.6.10", checks.one_of(*FIRMWARES))  # which of ODrive's DBCs
    encoder: str = checks.opt("cyclic", checks.one_of("cyclic", "request"))  # estimates sent or asked for
    gear_ratio: object = checks.opt(1.0, checks.per_wheel(0.0, 1e6))  # motor turns per wheel turn
    direction: object = checks.opt(1, checks.per_wheel_sign)  # +1, or -1 for a motor mounted reversed
    torque_limit: object = checks.opt(math.inf, checks.per_wheel(0.0, math.inf))  # [N m] at the motor
    record: str | None = checks.opt(None, checks.text_value)  # python-can log of the run's frames
    replay: str | None = checks.opt(None, checks.text_value)  # a recorded log: no drive needed


TRANSPORT = Transport("odrive", ODriveOptions,
                      lambda name, spec, system_name, options, index: ODriveWheels(name, spec, system_name,
                                                                                   options=options),
                      description="a robot plant whose wheel motors are ODrives on CAN (CANSimple)")
