"""Two simulated ODrives (right and left wheel) and the robot body they drive, on a CAN bus,
behaving like the firmware where a driver can tell: each axis boots IDLE; it applies torque
only in CLOSED_LOOP_CONTROL with TORQUE_CONTROL; Clear_Errors clears its error; an axis error
puts it IDLE and shows in its heartbeat; estimates are cyclic or answer an RTR request.

Free-running (the default), as the hardware: the pair runs on its own clock, the wheel
dynamics at ``physics_hz`` (1 kHz); a Set_Input_Torque is applied when it arrives; heartbeats
go out every ``heartbeat_rate_ms`` (100 ms, the firmware's default) and encoder estimates every
``encoder_rate_ms`` (10 ms), whatever the master does. Firmware 0.6 also answers Get_Version and
endpoint access (RxSdo read/write, TxSdo reply) for the endpoints of
:mod:`.endpoints`, and implements the axis watchdog: with ``enable_watchdog`` and a
``watchdog_timeout``, an axis in closed loop that receives no frame for that long gets
WATCHDOG_TIMER_EXPIRED and goes IDLE (zero torque). Every CANSimple frame to the axis feeds it.

Lockstep (``clock = "lockstep"``, for bit-exact comparisons): the pair advances one step of
``dt`` each time both axes received a Set_Input_Torque while at least one is in closed loop, then
sends each axis's heartbeat and, when cyclic, its estimates. Between runs heartbeats go out
every 100 ms.

The body: the thesis's dynamics (eq. 1) driven by the two wheel torques (motor torque times the
gear ratio, signed by the mounting direction), plus each wheel's own inertia J_w and viscous
friction b_w (zero by default).

``python -m bridges.odrive.sim --interface socketcan --channel vcan0`` serves a pair from its
own process (``--fault-at 3 --fault-node 1``: DRV_FAULT 3 s after closed loop; ``--silent-at``:
that drive falls silent, as one that lost power; ``--bus-off-at``: an error frame reporting
bus-off; ``--lockstep``).
"""

from __future__ import annotations

import sys
import threading
import time

import can

from formation_law.params import RobotParams

from ..wheelbase import CAN_ERR_BUSOFF, Body, serve_simulated_pair
from . import endpoints as ep
from .cansimple import (
    CLEAR_ERRORS,
    CLOSED_LOOP,
    GET_ENCODER_ESTIMATES,
    GET_VERSION,
    HEARTBEAT,
    IDLE,
    RX_SDO,
    SET_AXIS_STATE,
    SET_CONTROLLER_MODE,
    SET_INPUT_TORQUE,
    TORQUE_CONTROL,
    TX_SDO,
    CanSimple,
    CanSimpleError,
)

DRV_FAULT = 0x20  # ODrive 0.6 AxisError bit


class Axis:
    """One ODrive axis as the bus sees it (and its configuration: rates, watchdog)."""

    def __init__(self, node: int, heartbeat_rate_ms: int = 100, encoder_rate_ms: int = 10):
        self.node = node
        self.state, self.error = IDLE, 0
        self.control_mode, self.input_mode = 0, 0
        self.torque = 0.0  # the last Set_Input_Torque
        self.angle = 0.0  # motor turns
        self.vel = 0.0  # motor rev/s
        self.config = {ep.WATCHDOG_TIMEOUT: 0.0, ep.ENABLE_WATCHDOG: False, ep.HEARTBEAT_RATE: heartbeat_rate_ms,
                       ep.ENCODER_RATE: encoder_rate_ms}
        self.fed = time.perf_counter()  # the watchdog's last feed
        self.silent = False  # lost power: sends nothing, applies nothing

    def applies_torque(self) -> bool:
        return (self.state == CLOSED_LOOP and self.control_mode == TORQUE_CONTROL and not self.error
                and not self.silent)


class SimulatedODrivePair:
    """The pair on ``bus`` (right, left node ids), see the module doc."""

    def __init__(self, bus, node_ids=(0, 1), robot: RobotParams = RobotParams(), dt: float = 0.01,
                 x0=(0.0, 0.0, 0.0, 0.0, 0.0), wheel_inertia: float = 0.0, wheel_friction: float = 0.0,
                 firmware: str = "0.6.10", gear_ratio: float = 1.0, direction=(1, 1), encoder: str = "cyclic",
                 fault_at: float | None = None, fault_node: int | None = None, fault_error: int = DRV_FAULT,
                 stuck_idle: int | None = None, clock: str = "free", physics_hz: float = 1000.0,
                 heartbeat_rate_ms: int = 100, encoder_rate_ms: int = 10, silent_at: float | None = None,
                 bus_off_at: float | None = None, encoder_phase_ms: float | None = None):
        if clock not in ("free", "lockstep"):
            raise ValueError(f"clock: 'free' or 'lockstep', got {clock!r}")
        self.bus, self.codec, self.clock = bus, CanSimple(firmware), clock
        self.axes = {n: Axis(n, heartbeat_rate_ms, encoder_rate_ms) for n in node_ids}
        self.node_r, self.node_l = node_ids
        self.dt = dt if clock == "lockstep" else 1.0 / physics_hz
        self.body = Body(robot, self.dt, x0, gear_ratio, direction, wheel_inertia, wheel_friction)
        self.encoder = encoder
        self.endpoints = ep.SHIPPED.get(firmware) if self.codec.has(RX_SDO) else None
        fault_node = fault_node if fault_node is not None else node_ids[0]
        self.fault = (fault_at, fault_node, fault_error)
        self.silent_at, self.bus_off_at = (silent_at, fault_node), bus_off_at
        self.watchdog_error = self.codec.error_bit("WATCHDOG_TIMER_EXPIRED")
        self.stuck_idle = stuck_idle  # a node that never leaves IDLE (not calibrated, say)
        self.steps = 0
        self.closed_at = None  # free-running: the clock time of the first closed loop (faults count from it)
        self.pending: dict = {}  # lockstep: node -> torque received this step
        self.applied: list = []  # lockstep, per step: (t, right motor torque, left motor torque) applied
        self.rejected = 0  # frames the DBC does not decode
        self.late_ticks = 0  # free-running: physics ticks run late (the process was not scheduled)
        # the estimates' phase: this long after the first torque command in closed loop (tests of
        # the worst case: an estimate just after the master reads); None: from the pair's start
        self.encoder_phase = None if encoder_phase_ms is None else encoder_phase_ms / 1000.0
        self._anchor = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._t0 = time.perf_counter()
        self._heartbeats()
        self._threads = [threading.Thread(target=self._run, daemon=True, name="odrive sim rx")]
        if clock == "free":
            self._threads.append(threading.Thread(target=self._tick, daemon=True, name="odrive sim clock"))
        for th in self._threads:
            th.start()

    @property
    def t(self) -> float:
        return self.steps * self.dt

    def _send(self, msg):
        try:
            self.bus.send(msg)
        except can.CanError:
            pass

    def _heartbeats(self, axes=None):
        for a in axes or self.axes.values():
            if not a.silent:
                self._send(self.codec.encode(a.node, HEARTBEAT, Axis_Error=a.error, Axis_State=a.state))

    def _estimates(self, a: Axis):
        if not a.silent:
            self._send(self.codec.encode(a.node, GET_ENCODER_ESTIMATES, Pos_Estimate=a.angle, Vel_Estimate=a.vel))

    def _endpoint(self, a: Axis, sig: dict):
        """RxSdo: a read is answered with TxSdo, a write sets the value (unknown ids: no answer)."""
        if self.endpoints is None:
            return
        by_id = {i: path for path, (i, _) in self.endpoints.ids.items()}
        path = by_id.get(int(sig["Endpoint_ID"]))
        if path is None:
            return
        if int(sig["Opcode"]) == ep.WRITE:
            a.config[path] = self.endpoints.decode(path, int(sig["Value"]))
        else:
            self._send(self.codec.encode(a.node, TX_SDO, Endpoint_ID=self.endpoints.id(path),
                                         Value=self.endpoints.encode(path, a.config[path])))

    def _command(self, node: int, name: str, sig: dict, remote: bool, arrived: float):
        a = self.axes[node]
        if a.silent:
            return
        a.fed = arrived  # every frame to the axis feeds its watchdog, from when it arrived
        if name == CLEAR_ERRORS:
            a.error = 0
        elif name == SET_CONTROLLER_MODE:
            a.control_mode, a.input_mode = int(sig["Control_Mode"]), int(sig["Input_Mode"])
        elif name == SET_AXIS_STATE:
            req = int(sig["Axis_Requested_State"])
            # closed loop is refused while an error is active (the axis stays IDLE)
            if node != self.stuck_idle:
                a.state = IDLE if req == CLOSED_LOOP and a.error else req
            if a.state == CLOSED_LOOP and self.closed_at is None:
                self.closed_at = time.perf_counter()
        elif name == GET_ENCODER_ESTIMATES and self.encoder == "request":
            self._estimates(a)
        elif name == GET_VERSION and remote:
            fw = [int(x) for x in self.codec.firmware.split(".")]
            hw = [int(x) for x in (self.endpoints.hw_version if self.endpoints else "3.6.0").split(".")]
            self._send(self.codec.encode(node, GET_VERSION, Protocol_Version=2, Hw_Version_Major=hw[0],
                                         Hw_Version_Minor=hw[1], Hw_Version_Variant=hw[2], Fw_Version_Major=fw[0],
                                         Fw_Version_Minor=fw[1], Fw_Version_Revision=fw[2]))
        elif name == RX_SDO:
            self._endpoint(a, sig)
        elif name == SET_INPUT_TORQUE:
            a.torque = float(sig["Input_Torque"])
            if self.encoder_phase is not None and a.state == CLOSED_LOOP:
                self._anchor, self.encoder_phase = self.steps * self.dt + self.encoder_phase, None
            if self.clock == "lockstep":
                self.pending[node] = a.torque
                if len(self.pending) == len(self.axes):
                    if any(x.state == CLOSED_LOOP for x in self.axes.values()):
                        self._step()
                    else:  # both axes IDLE: the robot stands, nothing to step
                        self.pending.clear()

    def _faults(self, since: float):
        """The injected faults due ``since`` s after the first closed loop."""
        at, an, err = self.fault
        if at is not None and since >= at - 1e-9 and not self.axes[an].error:
            self.axes[an].error, self.axes[an].state = err, IDLE
            self.fault = (None, an, err)
        at, an = self.silent_at
        if at is not None and since >= at - 1e-9:
            self.axes[an].silent = True
            self.silent_at = (None, an)
        if self.bus_off_at is not None and since >= self.bus_off_at - 1e-9:
            self.bus_off_at = None
            self._send(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, dlc=8, data=bytes(8)))

    def _physics(self):
        """One step of the body with the torques applied now (the lock is held)."""
        tm = {n: (a.torque if a.applies_torque() else 0.0) for n, a in self.axes.items()}
        vel = self.body.step(tm[self.node_r], tm[self.node_l])
        for node, v in zip((self.node_r, self.node_l), vel):
            a = self.axes[node]
            a.vel = v  # motor rev/s
            a.angle += v * self.dt
        self.steps += 1
        return tm

    def _step(self):  # lockstep
        self.pending.clear()
        self._faults(self.t)
        tm = {n: (a.torque if a.applies_torque() else 0.0) for n, a in self.axes.items()}
        self.applied.append((self.t, tm[self.node_r], tm[self.node_l]))
        self._physics()
        self._heartbeats()
        if self.encoder == "cyclic":
            for a in self.axes.values():
                self._estimates(a)

    def _tick(self):
        """Free-running: the physics at 1/dt, estimates and heartbeats at their rates, the
        watchdog, on the wall clock."""
        due_hb = {n: 0.0 for n in self.axes}
        due_enc = {n: 0.0 for n in self.axes}
        while not self._stop.is_set():
            now = time.perf_counter()
            target = int((now - self._t0) / self.dt)
            with self._lock:
                if target - self.steps > 100:  # not scheduled for 0.1 s: the clock jumps, counted
                    self.late_ticks += target - self.steps - 100
                    self.steps = target - 100
                while self.steps < target:
                    self._physics()
                if self.closed_at is not None:
                    self._faults(now - self.closed_at)
                for a in self.axes.values():
                    wd = a.config[ep.WATCHDOG_TIMEOUT]
                    if (a.state == CLOSED_LOOP and a.config[ep.ENABLE_WATCHDOG] and wd > 0
                            and now - a.fed > wd):
                        a.error |= self.watchdog_error
                        a.state = IDLE
                        self._heartbeats([a])  # the error shows at once
                t = self.steps * self.dt
                if self._anchor is not None:
                    due_enc = {n: self._anchor for n in self.axes}
                    self._anchor = None
                for n, a in self.axes.items():
                    hb, enc = a.config[ep.HEARTBEAT_RATE] / 1000.0, a.config[ep.ENCODER_RATE] / 1000.0
                    if hb > 0 and t >= due_hb[n]:
                        self._heartbeats([a])
                        due_hb[n] = max(due_hb[n] + hb, t)
                    if enc > 0 and self.encoder == "cyclic" and t >= due_enc[n]:
                        self._estimates(a)
                        due_enc[n] = max(due_enc[n] + enc, t)
            time.sleep(max(0.0, self._t0 + (self.steps + 1) * self.dt - time.perf_counter()))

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
            if self.clock == "lockstep" and now - last_hb >= 0.1:  # between runs: the default 100 ms heartbeat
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
        if name in (HEARTBEAT, TX_SDO) or (name in (GET_ENCODER_ESTIMATES, GET_VERSION) and not msg.is_remote_frame):
            return None  # what drives send, not receive
        with self._lock:
            # the frame's arrival (its receive timestamp) on this clock: a late reader is not a late frame
            late = max(0.0, time.time() - msg.timestamp) if msg.timestamp else 0.0
            arrived = time.perf_counter() - late
            self._command(node, name, sig, msg.is_remote_frame, arrived)
        return name

    def close(self):
        self._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)
        self.bus.shutdown()


def main(argv=None) -> int:
    def extra(ap):
        ap.add_argument("--firmware", default="0.6.10", choices=["0.6.10", "0.5.6"])
        ap.add_argument("--encoder", default="cyclic", choices=["cyclic", "request"])
        ap.add_argument("--lockstep", action="store_true", help="step once per torque pair (bit-exact comparisons)")
        ap.add_argument("--heartbeat-rate-ms", type=int, default=100)
        ap.add_argument("--encoder-rate-ms", type=int, default=10)
        ap.add_argument("--physics-hz", type=float, default=1000.0)
        ap.add_argument("--encoder-phase-ms", type=float, help="estimates this long after the first torque command")
        ap.add_argument("--silent-at", type=float, help="the fault node falls silent this long after closed loop [s]")
        ap.add_argument("--bus-off-at", type=float, help="an error frame: bus-off, this long after closed loop")

    return serve_simulated_pair("odrive", lambda bus, a: SimulatedODrivePair(
        bus, tuple(a.nodes), x0=tuple(a.x0), firmware=a.firmware, encoder=a.encoder, fault_at=a.fault_at,
        fault_node=a.fault_node, clock="lockstep" if a.lockstep else "free", physics_hz=a.physics_hz,
        heartbeat_rate_ms=a.heartbeat_rate_ms, encoder_rate_ms=a.encoder_rate_ms, silent_at=a.silent_at,
        bus_off_at=a.bus_off_at, encoder_phase_ms=a.encoder_phase_ms), argv, (0, 1), extra)


if __name__ == "__main__":
    sys.exit(main())
