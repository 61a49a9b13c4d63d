"""ODrive motor drivers on the bus: a robot whose two wheel actuators speak CANSimple.

CANSimple: CAN id = node_id << 5 | cmd. Used here: Heartbeat 0x01 (u32 axis error, u8 axis
state, u8 procedure result, u8 trajectory done), Get_Encoder_Estimates 0x09 (float32 position
[rev], float32 velocity [rev/s]), Set_Input_Torque 0x0E (float32 torque [N m]).

:class:`ODriveWheels` stands in for a ``RobotPlant`` (same variables): the plant's force and
torque become per-wheel torques with the wheel radius r and half axle R; the wheels' encoder
velocities become v and w again; the pose is integrated from them (the kinematics of eq. 1)
and the acceleration is the difference of successive velocity estimates.

:class:`SimulatedODrivePair` is the test stand-in for the two drivers and the robot on its
wheels: the thesis's body dynamics (eq. 1) driven by the two wheel torques, plus each wheel's
own inertia J_w and viscous friction b_w (zero by default). It advances one communication
step each time both wheels received a torque command (the lockstep emulation of a driver
that streams its estimates at the loop rate).
"""

from __future__ import annotations

import logging
import math
import struct
import threading
import time
from dataclasses import dataclass

import can

from formation_law.params import RobotParams
from formation_law.robot import (
    kinematics,
    plant_step,
    rk4,
    robot_force,
    robot_velocity,
    separation_bearing,
    wheel_speeds,
    wheel_torques,
    wheeled_derivative,
)
from orchestrator.core import checks
from orchestrator.core.component import Component, describe_fmu
from orchestrator.core.transports import Transport, parse_options

from .can import open_bus
from .common import BridgeError, BridgeProtocolError, BridgeTimeout, Counters

logger = logging.getLogger(__name__)

HEARTBEAT, GET_ENCODER_ESTIMATES, SET_INPUT_TORQUE = 0x01, 0x09, 0x0E
AXIS_STATE_CLOSED_LOOP = 8
TWO_PI = 2.0 * math.pi


def cansimple_id(node_id: int, cmd: int) -> int:
    return (node_id << 5) | cmd


def split_id(arb: int) -> tuple[int, int]:
    return arb >> 5, arb & 0x1F


def _robot_params(params: dict) -> RobotParams:
    kw = {k[len("robot."):]: v for k, v in params.items() if k.startswith("robot.")}
    return RobotParams(**kw)


class ODriveWheels(Component):
    """A robot plant whose wheel motors are ODrives on a CAN bus (options:
    :class:`ODriveOptions`, from ``spec.remote`` unless given)."""

    def __init__(self, name: str, spec, system_name: str = "formation", bus=None, options=None):
        o = options or parse_options(spec.remote or {}, f"component '{name}'", BridgeError)[1]
        self.name = name
        self.md, self.variables = describe_fmu(spec.source)
        self.node_r, self.node_l = o.node_ids
        self.timeout = o.timeout
        self.where = f"{o.interface}:{o.channel}"
        self.bus = bus or open_bus(o.interface, o.channel)
        self.counters = Counters()
        self.heartbeats = {self.node_r: 0, self.node_l: 0}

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
        # the drivers must be alive: one heartbeat from each
        self._wait(lambda: all(self.heartbeats.values()), "heartbeat", start_time)

    def _handle(self, msg, fresh: dict):
        node, cmd = split_id(msg.arbitration_id)
        if node not in (self.node_r, self.node_l) or msg.is_extended_id:
            return
        if cmd == HEARTBEAT and msg.dlc >= 5:
            err, state = struct.unpack_from("<IB", bytes(msg.data))
            self.heartbeats[node] += 1
            if err:
                raise BridgeProtocolError(self.name, self.t, f"ODrive node {node}: axis error 0x{err:x}")
            if state != AXIS_STATE_CLOSED_LOOP:
                self.counters.add("stale")
        elif cmd == GET_ENCODER_ESTIMATES:
            if msg.dlc != 8:
                self.counters.add("malformed")
                return
            pos, vel = struct.unpack("<ff", bytes(msg.data))
            if not (math.isfinite(pos) and math.isfinite(vel)):
                self.counters.add("malformed")
                return
            fresh[node] = vel * TWO_PI  # rev/s -> rad/s
            self.counters.add("received")

    def _wait(self, done, what, t, fresh=None):
        deadline = time.perf_counter() + self.timeout
        fresh = fresh if fresh is not None else {}
        while not done():
            left = deadline - time.perf_counter()
            if left <= 0:
                raise BridgeTimeout(self.name, t, f"no {what} from ODrive nodes {self.node_r}, {self.node_l} on "
                                                  f"{self.where} within {self.timeout:g} s")
            msg = self.bus.recv(timeout=left)
            if msg is not None:
                self._handle(msg, fresh)
        return fresh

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
        vals = {"pose.x": x[0], "pose.y": x[1], "pose.theta": x[2], "vel.v": x[3], "vel.w": x[4],
                "acc.v_dot": self.acc[0], "acc.w_dot": self.acc[1], "sep.L": L, "sep.psi": psi,
                "wheel.omega_r": wr, "wheel.omega_l": wl}
        return vals

    def get_outputs(self):
        vals = self._compute()
        return [vals[n] for n in self.outputs]

    def step(self, t, h):
        self.t = t
        tr, tl = wheel_torques(self.in_values.get("torque.tau_v", 0.0), self.in_values.get("torque.tau_w", 0.0),
                               self.p)
        for node, torque in ((self.node_r, tr), (self.node_l, tl)):
            self.bus.send(can.Message(arbitration_id=cansimple_id(node, SET_INPUT_TORQUE),
                                      data=struct.pack("<f", torque), is_extended_id=False))
            self.counters.add("sent")
        fresh: dict = {}
        self._wait(lambda: len(fresh) == 2, "encoder estimates", t, fresh)
        v_new, w_new = robot_velocity(fresh[self.node_r], fresh[self.node_l], self.p)
        x = self.x
        # pose: the kinematics of eq. (1) with the velocities at both ends of the step (trapezoid)
        k0 = kinematics(x[2], x[3], x[4], self.p.d)
        k1 = kinematics(x[2] + 0.5 * h * (x[4] + w_new), v_new, w_new, self.p.d)
        self.acc = ((v_new - x[3]) / h, (w_new - x[4]) / h)
        self.x = [x[0] + 0.5 * h * (k0[0] + k1[0]), x[1] + 0.5 * h * (k0[1] + k1[1]), x[2] + 0.5 * h * (x[4] + w_new),
                  v_new, w_new]

    def get_extra(self, names):
        return [math.nan] * len(names)

    def terminate(self):
        for node in (self.node_r, self.node_l):
            try:
                self.bus.send(can.Message(arbitration_id=cansimple_id(node, SET_INPUT_TORQUE),
                                          data=struct.pack("<f", 0.0), is_extended_id=False))
            except Exception:
                logger.debug("zero torque not sent", exc_info=True)
        try:
            self.bus.shutdown()
        except Exception:
            logger.debug("bus shutdown failed", exc_info=True)

    def stats(self) -> dict:
        return {"transport": "odrive", "bus": self.where, "heartbeats": dict(self.heartbeats),
                **self.counters.as_dict()}


class SimulatedODrivePair:
    """Two simulated ODrives (right, left) and the robot body they drive, on a bus."""

    def __init__(self, bus, node_ids=(0, 1), robot: RobotParams = RobotParams(), dt: float = 0.01,
                 x0=(0.0, 0.0, 0.0, 0.0, 0.0), wheel_inertia: float = 0.0, wheel_friction: float = 0.0):
        self.bus, self.node_r, self.node_l = bus, node_ids[0], node_ids[1]
        self.robot, self.dt = robot, dt
        self.J_w, self.b_w = wheel_inertia, wheel_friction
        self.x = tuple(x0)
        self.angles = [0.0, 0.0]
        self.torque = {}
        self.steps = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="odrive sim")
        self._send_heartbeats()
        self._thread.start()

    def _send(self, node, cmd, data):
        self.bus.send(can.Message(arbitration_id=cansimple_id(node, cmd), data=data, is_extended_id=False))

    def _send_heartbeats(self):
        for node in (self.node_r, self.node_l):
            self._send(node, HEARTBEAT, struct.pack("<IBBBx", 0, AXIS_STATE_CLOSED_LOOP, 0, 0))

    def _step(self):
        t_r, t_l = self.torque.pop(self.node_r), self.torque.pop(self.node_l)
        if self.J_w == 0.0 and self.b_w == 0.0:
            self.x = plant_step(self.x, robot_force(t_r, t_l, self.robot), self.dt, self.robot)
        else:
            self.x = rk4(wheeled_derivative, self.x, self.dt, t_r, t_l, self.robot, self.J_w, self.b_w)
        wr, wl = wheel_speeds(self.x[3], self.x[4], self.robot)
        for i, (node, w) in enumerate(((self.node_r, wr), (self.node_l, wl))):
            self.angles[i] += w * self.dt
            self._send(node, GET_ENCODER_ESTIMATES, struct.pack("<ff", self.angles[i] / TWO_PI, w / TWO_PI))
        self.steps += 1

    def _run(self):
        last_hb = time.perf_counter()
        while not self._stop.is_set():
            now = time.perf_counter()
            if now - last_hb >= 0.1:  # ODrives send their heartbeat every 100 ms
                self._send_heartbeats()
                last_hb = now
            try:
                msg = self.bus.recv(timeout=0.05)
            except Exception:
                if self._stop.is_set():
                    return
                continue
            if msg is None:
                continue
            node, cmd = split_id(msg.arbitration_id)
            if node in (self.node_r, self.node_l) and cmd == SET_INPUT_TORQUE and msg.dlc >= 4:
                (torque,) = struct.unpack_from("<f", bytes(msg.data))
                if math.isfinite(torque):
                    self.torque[node] = torque
                if len(self.torque) == 2:
                    self._step()

    def close(self):
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.bus.shutdown()


@dataclass(frozen=True)
class ODriveOptions:
    """``[remote."<robot>.plant"]`` with ``transport = "odrive"``: the plant's wheels are two
    ODrives speaking CANSimple."""

    interface: str = checks.opt("socketcan", checks.text_value)
    channel: str = checks.opt("vcan0", checks.text_value)
    node_ids: tuple = checks.opt((0, 1), checks.node_ids)  # right, left
    timeout: float = checks.opt(0.5, checks.positive(3600.0))  # [s]


TRANSPORT = Transport("odrive", ODriveOptions,
                      lambda name, spec, system_name, options, index: ODriveWheels(name, spec, system_name,
                                                                                   options=options),
                      description="a robot plant whose wheel motors are ODrives on CAN (CANSimple)")
