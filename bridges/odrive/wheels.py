"""ODrive motor drivers on the bus: a robot whose two wheel actuators speak CANSimple.

:class:`ODriveWheels` stands in for a ``RobotPlant`` (same variables): the plant's force and
torque become per-wheel torques with the wheel radius r and half axle R, then motor torques
(divided by the gear ratio, signed by the mounting direction, clipped to the torque limit);
the encoder velocities become wheel speeds, then v and w; the pose is integrated from them
(the kinematics of eq. 1) and the acceleration is the difference of successive velocities.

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

from formation_law.params import RobotParams
from formation_law.robot import kinematics, robot_velocity, separation_bearing, wheel_speeds, wheel_torques
from orchestrator.core import checks
from orchestrator.core.component import Component, describe_fmu
from orchestrator.core.transports import Transport, parse_options

from ..can import open_bus
from ..can.buses import RecordingBus, ReplayBus
from ..common import BridgeError, BridgeProtocolError, BridgeTimeout, Counters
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

TWO_PI = 2.0 * math.pi


def _robot_params(params: dict) -> RobotParams:
    kw = {k[len("robot."):]: v for k, v in params.items() if k.startswith("robot.")}
    return RobotParams(**kw)


def _pair(value, what):
    return tuple(value) if isinstance(value, list | tuple) else (value, value)


class ODriveWheels(Component):
    """A robot plant whose wheel motors are ODrives on a CAN bus (options:
    :class:`ODriveOptions`, from ``spec.remote`` unless given)."""

    def __init__(self, name: str, spec, system_name: str = "formation", bus=None, options=None):
        o = options or parse_options(spec.remote or {}, f"component '{name}'", BridgeError)[1]
        self.name, self.o = name, o
        self.md, self.variables = describe_fmu(spec.source)
        self.codec = CanSimple(o.firmware)
        self.node_r, self.node_l = o.node_ids
        self.nodes = (self.node_r, self.node_l)
        self.side = {self.node_r: "right", self.node_l: "left"}
        self.gear = dict(zip(self.nodes, _pair(o.gear_ratio, "gear_ratio")))
        self.direction = dict(zip(self.nodes, _pair(o.direction, "direction")))
        self.limit = dict(zip(self.nodes, _pair(o.torque_limit, "torque_limit")))
        self.timeout = o.timeout
        if o.replay:
            bus, self.where = ReplayBus(o.replay), f"replay {o.replay}"
        else:
            self.where = f"{o.interface}:{o.channel}"
            bus = bus or open_bus(o.interface, o.channel)
        self.bus = RecordingBus(bus, o.record) if o.record else bus
        self.counters = Counters()
        self.heartbeats = {n: 0 for n in self.nodes}
        self.state = {n: None for n in self.nodes}
        self.error = {n: 0 for n in self.nodes}
        self.t = 0.0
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
            # motor rev/s -> wheel rad/s
            fresh[node] = vel * TWO_PI / self.gear[node] * self.direction[node]
            self.counters.add("received")

    def _wait(self, done, what, fresh=None, running=True):
        deadline = time.perf_counter() + self.timeout
        fresh = fresh if fresh is not None else {}
        while not done():
            left = deadline - time.perf_counter()
            if left <= 0:
                raise BridgeTimeout(self.name, self.t, f"no {what} from ODrive nodes {self.node_r}, {self.node_l} "
                                                       f"on {self.where} within {self.timeout:g} s")
            msg = self.bus.recv(timeout=left)
            if msg is not None:
                self._handle(msg, fresh, running)
        return fresh

    # -- the component -----------------------------------------------------------------------
    def setup(self, start_time, stop_time, parameters, inputs, outputs):
        p = parameters
        self.p = _robot_params(parameters)
        self.leader_p = RobotParams(d=parameters.get("leader.d", 0.4))
        self.x = [p.get("init.x", 0.0), p.get("init.y", 0.0), p.get("init.theta", 0.0), p.get("init.v", 0.0),
                  p.get("init.w", 0.0)]
        self.acc = (0.0, 0.0)
        self.inputs, self.outputs = list(inputs), list(outputs)
        self.in_values = {n: 0.0 for n in self.variables if self.variables[n].causality == "input"}
        self.t = start_time
        self._startup()

    def _startup(self):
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
                                                         f"{self.timeout:g} s after it was requested") from None

    def set_inputs(self, values, which=None):
        names = self.inputs if which is None else [self.inputs[i] for i in which]
        for n, val in zip(names, values):
            self.in_values[n] = val

    def _compute(self):
        x = self.x
        lp = (self.in_values.get("leader_pose.x", 0.0), self.in_values.get("leader_pose.y", 0.0),
              self.in_values.get("leader_pose.theta", 0.0))
        L, psi = separation_bearing(lp, x, self.leader_p)
        wr, wl = wheel_speeds(x[3], x[4], self.p)
        return {"pose.x": x[0], "pose.y": x[1], "pose.theta": x[2], "vel.v": x[3], "vel.w": x[4],
                "acc.v_dot": self.acc[0], "acc.w_dot": self.acc[1], "sep.L": L, "sep.psi": psi,
                "wheel.omega_r": wr, "wheel.omega_l": wl}

    def get_outputs(self):
        vals = self._compute()
        return [vals[n] for n in self.outputs]

    def get_extra(self, names):
        vals = self._compute()
        return [vals.get(n, math.nan) for n in names]

    def _motor_torque(self, node, wheel_torque):
        tm = wheel_torque / self.gear[node] * self.direction[node]
        lim = self.limit[node]
        if abs(tm) > lim:
            self.counters.add("saturated")
            tm = math.copysign(lim, tm)
        return tm

    def step(self, t, h):
        self.t = t
        tr, tl = wheel_torques(self.in_values.get("torque.tau_v", 0.0), self.in_values.get("torque.tau_w", 0.0),
                               self.p)
        for node, torque in ((self.node_r, tr), (self.node_l, tl)):
            self._send(node, SET_INPUT_TORQUE, Input_Torque=self._motor_torque(node, torque))
        if self.o.encoder == "request":
            for node in self.nodes:
                self._send(node, GET_ENCODER_ESTIMATES, remote=True)
        fresh: dict = {}
        self._wait(lambda: len(fresh) == 2, "encoder estimates", fresh)
        v_new, w_new = robot_velocity(fresh[self.node_r], fresh[self.node_l], self.p)
        x = self.x
        # pose: the kinematics of eq. (1) with the velocities at both ends of the step (trapezoid)
        k0 = kinematics(x[2], x[3], x[4], self.p.d)
        k1 = kinematics(x[2] + 0.5 * h * (x[4] + w_new), v_new, w_new, self.p.d)
        self.acc = ((v_new - x[3]) / h, (w_new - x[4]) / h)
        self.x = [x[0] + 0.5 * h * (k0[0] + k1[0]), x[1] + 0.5 * h * (k0[1] + k1[1]), x[2] + 0.5 * h * (x[4] + w_new),
                  v_new, w_new]

    def terminate(self):
        """Zero torque and IDLE to both axes (whatever happened before), then the bus closes."""
        if self._closed:
            return
        self._closed = True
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
    node_ids: tuple = checks.opt((0, 1), checks.node_ids)  # right, left
    timeout: float = checks.opt(0.5, checks.positive(3600.0))  # [s]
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
