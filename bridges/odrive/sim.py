"""Two simulated ODrives (right and left wheel) and the robot body they drive, on a CAN bus,
behaving like the firmware where a driver can tell: each axis boots IDLE; it applies torque
only in CLOSED_LOOP_CONTROL with TORQUE_CONTROL; Clear_Errors clears its error; an axis error
puts it IDLE and shows in its heartbeat; estimates are cyclic or answer an RTR request.

Lockstep: the pair advances one step of ``dt`` each time both axes received a
Set_Input_Torque (applied or ignored) while at least one is in closed loop, then sends each
axis's heartbeat and, when cyclic, encoder estimates: a drive configured with
``heartbeat_rate_ms`` and ``encoder_rate_ms`` at the loop period. Between runs heartbeats
go out every 100 ms. The body: the thesis's dynamics (eq. 1) driven by the two wheel torques
(motor torque times the gear ratio, signed by the mounting direction), plus each wheel's own inertia J_w and
viscous friction b_w (zero by default).

``python -m bridges.odrive.sim --interface socketcan --channel vcan0`` serves a pair from its
own process (``--fault-at 3 --fault-node 1`` injects a DRV_FAULT at t = 3 s).
"""

from __future__ import annotations

import sys
import threading
import time

import can

from formation_law.params import RobotParams

from ..wheelbase import Body, serve_simulated_pair
from .cansimple import (
    CLEAR_ERRORS,
    CLOSED_LOOP,
    GET_ENCODER_ESTIMATES,
    HEARTBEAT,
    IDLE,
    SET_AXIS_STATE,
    SET_CONTROLLER_MODE,
    SET_INPUT_TORQUE,
    TORQUE_CONTROL,
    CanSimple,
    CanSimpleError,
)

DRV_FAULT = 0x20  # ODrive 0.6 AxisError bit


class Axis:
    """One ODrive axis as the bus sees it."""

    def __init__(self, node: int):
        self.node = node
        self.state, self.error = IDLE, 0
        self.control_mode, self.input_mode = 0, 0
        self.torque = 0.0  # the last Set_Input_Torque
        self.angle = 0.0  # motor turns
        self.vel = 0.0  # motor rev/s

    def applies_torque(self) -> bool:
        return self.state == CLOSED_LOOP and self.control_mode == TORQUE_CONTROL and not self.error


class SimulatedODrivePair:
    """The pair on ``bus`` (right, left node ids), see the module doc."""

    def __init__(self, bus, node_ids=(0, 1), robot: RobotParams = RobotParams(), dt: float = 0.01,
                 x0=(0.0, 0.0, 0.0, 0.0, 0.0), wheel_inertia: float = 0.0, wheel_friction: float = 0.0,
                 firmware: str = "0.6.10", gear_ratio: float = 1.0, direction=(1, 1), encoder: str = "cyclic",
                 fault_at: float | None = None, fault_node: int | None = None, fault_error: int = DRV_FAULT,
                 stuck_idle: int | None = None):
        self.bus, self.codec = bus, CanSimple(firmware)
        self.axes = {n: Axis(n) for n in node_ids}
        self.node_r, self.node_l = node_ids
        self.dt = dt
        self.body = Body(robot, dt, x0, gear_ratio, direction, wheel_inertia, wheel_friction)
        self.encoder = encoder
        self.fault = (fault_at, fault_node if fault_node is not None else node_ids[0], fault_error)
        self.stuck_idle = stuck_idle  # a node that never leaves IDLE (not calibrated, say)
        self.steps = 0
        self.pending: dict = {}  # node -> torque received this step
        self.applied: list = []  # per step: (t, right motor torque, left motor torque) applied
        self.rejected = 0  # frames the DBC does not decode
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="odrive sim")
        self._heartbeats()
        self._thread.start()

    @property
    def t(self) -> float:
        return self.steps * self.dt

    def _send(self, msg):
        try:
            self.bus.send(msg)
        except can.CanError:
            pass

    def _heartbeats(self):
        for a in self.axes.values():
            self._send(self.codec.encode(a.node, HEARTBEAT, Axis_Error=a.error, Axis_State=a.state))

    def _estimates(self, a: Axis):
        self._send(self.codec.encode(a.node, GET_ENCODER_ESTIMATES, Pos_Estimate=a.angle, Vel_Estimate=a.vel))

    def _command(self, node: int, name: str, sig: dict):
        a = self.axes[node]
        if name == CLEAR_ERRORS:
            a.error = 0
        elif name == SET_CONTROLLER_MODE:
            a.control_mode, a.input_mode = int(sig["Control_Mode"]), int(sig["Input_Mode"])
        elif name == SET_AXIS_STATE:
            req = int(sig["Axis_Requested_State"])
            # closed loop is refused while an error is active (the axis stays IDLE)
            if node != self.stuck_idle:
                a.state = IDLE if req == CLOSED_LOOP and a.error else req
        elif name == GET_ENCODER_ESTIMATES and self.encoder == "request":
            self._estimates(a)
        elif name == SET_INPUT_TORQUE:
            a.torque = float(sig["Input_Torque"])
            self.pending[node] = a.torque
            if len(self.pending) == len(self.axes):
                if any(x.state == CLOSED_LOOP for x in self.axes.values()):
                    self._step()
                else:  # both axes IDLE: the robot stands, nothing to step
                    self.pending.clear()

    def _step(self):
        self.pending.clear()
        at, an, err = self.fault
        if at is not None and self.t >= at - 1e-9 and not self.axes[an].error:
            self.axes[an].error, self.axes[an].state = err, IDLE
            self.fault = (None, an, err)
        tm = {n: (a.torque if a.applies_torque() else 0.0) for n, a in self.axes.items()}
        self.applied.append((self.t, tm[self.node_r], tm[self.node_l]))
        vel = self.body.step(tm[self.node_r], tm[self.node_l])
        for node, v in zip((self.node_r, self.node_l), vel):
            a = self.axes[node]
            a.vel = v  # motor rev/s
            a.angle += v * self.dt
        self.steps += 1
        self._heartbeats()
        if self.encoder == "cyclic":
            for a in self.axes.values():
                self._estimates(a)

    def _run(self):
        last_hb = time.perf_counter()
        while True:
            if self._stop.is_set():  # what was sent before close() is still handled
                msg = self.bus.recv(timeout=0.0)
                if msg is None:
                    return
                self._handle(msg)
                continue
            now = time.perf_counter()
            if now - last_hb >= 0.1:  # between runs: the firmware's default 100 ms heartbeat
                with self._lock:
                    self._heartbeats()
                last_hb = now
            try:
                msg = self.bus.recv(timeout=0.05)
            except Exception:
                if self._stop.is_set():
                    return
                continue
            if msg is not None and self._handle(msg) == SET_INPUT_TORQUE:
                last_hb = time.perf_counter()

    def _handle(self, msg):
        """One received frame; returns its command name (None if it is not one for the pair)."""
        if msg.is_error_frame or (msg.arbitration_id >> 5) not in self.axes:
            return None
        try:
            node, name, sig = self.codec.decode(msg)
        except CanSimpleError:
            self.rejected += 1
            return None
        if name == HEARTBEAT or (name == GET_ENCODER_ESTIMATES and not msg.is_remote_frame):
            return None  # what drives send, not receive
        with self._lock:
            self._command(node, name, sig)
        return name

    def close(self):
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.bus.shutdown()


def main(argv=None) -> int:
    def extra(ap):
        ap.add_argument("--firmware", default="0.6.10", choices=["0.6.10", "0.5.6"])
        ap.add_argument("--encoder", default="cyclic", choices=["cyclic", "request"])

    return serve_simulated_pair("odrive", lambda bus, a: SimulatedODrivePair(
        bus, tuple(a.nodes), x0=tuple(a.x0), firmware=a.firmware, encoder=a.encoder, fault_at=a.fault_at,
        fault_node=a.fault_node), argv, (0, 1), extra)


if __name__ == "__main__":
    sys.exit(main())
