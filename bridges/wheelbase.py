"""What every real-drive plant shares: a robot plant (same variables as ``RobotPlant``) whose
two wheels are driven by motor drivers on a bus, and the simulated robot body those drivers
move in the tests.

:class:`WheelBase` turns the plant's force and torque into per-wheel torques with the wheel
radius r and half axle R, then into motor torques (divided by the gear ratio, signed by the
mounting direction, clipped to the torque limit); the measured wheel speeds become v and w; the
pose is integrated from them (the kinematics of eq. 1, trapezoid over the step) and the
acceleration is the difference of successive velocities. A transport implements ``_startup``,
``_exchange(motor torques) -> wheel speeds [rad/s]`` and ``_shutdown``.

:class:`Body` is the thesis's dynamics (eq. 1) driven by the two wheel torques, plus each
wheel's own inertia J_w and viscous friction b_w (zero by default).
"""

from __future__ import annotations

import logging
import math
import time

from cosim_core.component import Component
from cosim_core.model import VarInfo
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

from .common import BridgeProtocolError, BridgeTimeout, Counters

logger = logging.getLogger(__name__)
AGES = ("drive.age_r", "drive.age_l")  # outputs: the age of the feedback each step used [s]
CAN_ERR_BUSOFF = 0x40  # SocketCAN error frame class (linux/can/error.h): the controller is bus-off


def robot_params(params: dict) -> RobotParams:
    kw = {k[len("robot."):]: v for k, v in params.items() if k.startswith("robot.")}
    return RobotParams(**kw)


def pair(value) -> tuple:
    """(right, left) from one value or two."""
    return tuple(value) if isinstance(value, list | tuple) else (value, value)


class Feedback:
    """Fresh feedback from drives that send on their own clock: per drive, the newest sample
    and its age (the time of its arrival, from the bus's receive timestamp, to the step that
    uses it); the checks of each step:

    - a sample older than ``max_age`` is counted, with one warning per drive; ``stale_steps``
      such steps in a row stop the run naming the drive;
    - a drive with no heartbeat for two of its heartbeat periods stops the run naming it;
    - CAN error frames are counted; one reporting bus-off stops the run naming the bus.
    """

    def __init__(self, owner: "WheelBase", max_age, stale_steps: int, heartbeat_s: float | None, clock=time.time):
        self.owner, self.max_age, self.stale_steps, self.heartbeat_s = owner, max_age, stale_steps, heartbeat_s
        self.clock = clock  # a replay's recorded time, else the wall clock
        self.latest = {n: None for n in owner.nodes}  # node -> (value, receive time [s, time.time()])
        self.before = {n: None for n in owner.nodes}  # node -> the sample before the latest
        self.heard = {n: None for n in owner.nodes}  # node -> the time of its last heartbeat
        self.streak = {n: 0 for n in owner.nodes}
        self.warned: set = set()
        self.ages = {n: [] for n in owner.nodes}
        self.fault: Exception | None = None  # set from a receive thread, raised by the step
        self.error_frames = 0

    def stamp(self, msg) -> float:
        """When a frame arrived: the bus's receive timestamp (kernel time on SocketCAN and
        udp_multicast; the recorded one in a replay), else now."""
        ts = getattr(msg, "timestamp", 0.0) or 0.0
        now = self.clock()
        return ts if 0.0 < ts <= now + 1.0 else now

    def sample(self, node, value, ts: float) -> None:
        cur = self.latest[node]
        if cur is None or ts >= cur[1]:
            if cur is not None and ts > cur[1]:
                self.before[node] = cur
            self.latest[node] = (value, ts)

    def value(self, node, extrapolate: bool, lead: float = 0.0):
        """The newest sample; with ``extrapolate``, carried along the slope of the last two
        samples to ``lead`` s after now: the instant the next torque goes out, where the step
        that the co-simulation promises ends (a sample up to one drive period old, a step with
        no new sample, the master's own work between read and next command: compensated to
        first order, over at most two sample intervals)."""
        v, ts = self.latest[node]
        prev = self.before[node]
        if not extrapolate or prev is None or ts - prev[1] < 5e-4 or ts - prev[1] > 0.1:
            return v
        span = min(max(0.0, self.clock() + lead - ts), 2.0 * (ts - prev[1]))
        return v + (v - prev[0]) / (ts - prev[1]) * span

    def heartbeat(self, node, ts: float) -> None:
        self.heard[node] = ts

    def error_frame(self, msg, where: str) -> None:
        self.error_frames += 1
        if msg.arbitration_id & CAN_ERR_BUSOFF and self.fault is None:
            self.fault = BridgeProtocolError(self.owner.name, self.owner.t, f"the CAN bus {where} is bus-off (an "
                                                                            "error frame reported it): the run stops")

    def reset(self) -> None:
        """Start of the run: what came before (the start-up backlog) does not count as fresh."""
        now = self.clock()
        self.heard = {n: now for n in self.owner.nodes}

    def check_heartbeats(self, t: float) -> None:
        """A drive with no heartbeat for two of its periods stops the run, named."""
        now, o = self.clock(), self.owner
        if self.heartbeat_s:
            for n, at in self.heard.items():
                if at is not None and now - at > 2.0 * self.heartbeat_s:
                    raise BridgeTimeout(o.name, t, f"{o.drive_name(n)}: no heartbeat for {now - at:.3g} s (its "
                                                   f"period is {self.heartbeat_s * 1e3:g} ms): the drive is silent")

    def check(self, t: float, h: float) -> dict:
        """The ages of the samples this step uses; raises when the run must stop."""
        if self.fault is not None:
            raise self.fault
        now, o = self.clock(), self.owner
        self.check_heartbeats(t)
        limit = self.max_age if self.max_age is not None else 2.0 * h
        ages = {}
        for n, cur in self.latest.items():
            age = max(0.0, now - cur[1])
            ages[n] = age
            self.ages[n].append(age)
            if age <= limit:
                self.streak[n] = 0
                continue
            o.counters.add("stale_samples")
            self.streak[n] += 1
            if n not in self.warned:
                self.warned.add(n)
                logger.warning("%s: %s: feedback %.3g s old at t = %g s (max_age %g s): is the drive sending its "
                               "estimates at the loop rate?", o.name, o.drive_name(n), age, t, limit)
            if self.streak[n] >= self.stale_steps:
                heard = self.heard.get(n)
                if self.heartbeat_s and heard is not None and now - heard > self.heartbeat_s:
                    raise BridgeTimeout(o.name, t, f"{o.drive_name(n)}: the drive is silent (no estimate for "
                                                   f"{age:.3g} s, no heartbeat for {now - heard:.3g} s)")
                raise BridgeTimeout(o.name, t, f"{o.drive_name(n)}: feedback older than max_age {limit:g} s for "
                                               f"{self.streak[n]} steps in a row (option stale_steps): the run stops")
        with o.counters.lock:
            o.counters.max_age_s = max(o.counters.max_age_s, *ages.values())
        return ages

    def stats(self) -> dict:
        out = {"error_frames": self.error_frames}
        for n, a in self.ages.items():
            if a:
                s = sorted(a)
                out[f"age_ms_{self.owner.side[n]}"] = {"p50": round(s[len(s) // 2] * 1e3, 3),
                                                       "p99": round(s[min(len(s) - 1, int(0.99 * len(s)))] * 1e3, 3),
                                                       "max": round(s[-1] * 1e3, 3)}
        return out


class WheelBase(Component):
    """A robot plant on two motor drivers (see the module doc)."""

    def __init__(self, name, variables, nodes, gear_ratio=1.0, direction=1, torque_limit=math.inf,
                 stall_torque=0.05, stall_time=2.0):
        variables = dict(variables)
        for i, n in enumerate(AGES):  # the feedback's age: outputs of this plant, none of the FMU's
            variables[n] = VarInfo(n, "Real", "output", "continuous", "s",
                                   f"age of the {('right', 'left')[i]} drive's feedback the step used", -1 - i, ())
        self.name, self.variables = name, variables
        self.stall = (stall_torque, stall_time)
        self.stalled = {}  # node -> how long its wheel has stood under torque
        self.stall_warned: set = set()
        self.ages = {n: 0.0 for n in nodes}
        self.feedback: Feedback | None = None
        self.sample_at = "end"  # free-running feedback: read at the end of the step ("end") or at its call
        self.guard = 0.002  # [s] "end": read this long before the end of the period (the master's own work)
        self._epoch = None  # perf_counter time of simulated time 0 on the plant's own clock
        self._end = None  # "end": the wall time (perf_counter) this step's feedback is read at
        self.lead = 0.0  # [s] "end": from the read to when the next step's torque goes out (estimated)
        self.nodes = tuple(nodes)  # (right, left)
        self.side = dict(zip(self.nodes, ("right", "left")))
        self.gear = dict(zip(self.nodes, pair(gear_ratio)))
        self.direction = dict(zip(self.nodes, pair(direction)))
        self.limit = dict(zip(self.nodes, pair(torque_limit)))
        self.counters = Counters()
        self.t = 0.0

    def setup(self, start_time, stop_time, parameters, inputs, outputs):
        p = parameters
        self.p = robot_params(parameters)
        self.leader_p = RobotParams(d=parameters.get("leader.d", 0.4))
        self.x = [p.get("init.x", 0.0), p.get("init.y", 0.0), p.get("init.theta", 0.0), p.get("init.v", 0.0),
                  p.get("init.w", 0.0)]
        self.acc = (0.0, 0.0)
        self.inputs, self.outputs = list(inputs), list(outputs)
        self.in_values = {n: 0.0 for n in self.variables if self.variables[n].causality == "input"}
        self.t = start_time
        self._startup()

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
                "wheel.omega_r": wr, "wheel.omega_l": wl, AGES[0]: self.ages[self.nodes[0]],
                AGES[1]: self.ages[self.nodes[1]]}

    def get_outputs(self):
        vals = self._compute()
        return [vals[n] for n in self.outputs]

    def get_extra(self, names):
        vals = self._compute()
        return [vals.get(n, math.nan) for n in names]

    def motor_torque(self, node, wheel_torque: float) -> float:
        tm = wheel_torque / self.gear[node] * self.direction[node]
        lim = self.limit[node]
        if abs(tm) > lim:
            self.counters.add("saturated")
            tm = math.copysign(lim, tm)
        return tm

    def wheel_speed(self, node, motor_rev_per_s: float) -> float:
        """A motor's velocity [rev/s] as its wheel's [rad/s]."""
        return motor_rev_per_s * 2.0 * math.pi / self.gear[node] * self.direction[node]

    def step(self, t, h):
        self.t = t
        tr, tl = wheel_torques(self.in_values.get("torque.tau_v", 0.0), self.in_values.get("torque.tau_w", 0.0),
                               self.p)
        tm = {self.nodes[0]: self.motor_torque(self.nodes[0], tr), self.nodes[1]: self.motor_torque(self.nodes[1], tl)}
        if self.sample_at == "end":  # the step lasts its period on the wall clock, as the hardware does
            # the plant's clock: the earliest a step was called (the master's pacer releases each
            # step on its own clock; the work before this step delays the call, never advances it)
            now = time.perf_counter()
            self._epoch = now - t if self._epoch is None else min(self._epoch, now - t)
            self._end = self._epoch + t + h - self.guard
            self.lead = self.guard + (now - self._epoch - t)  # the read -> the next torque, as this step
        w = self._exchange(tm)
        if self.feedback is not None:
            self.ages = self.feedback.check(t, h)
        self._plausible(tm, w, h)
        v_new, w_new = robot_velocity(w[self.nodes[0]], w[self.nodes[1]], self.p)
        x = self.x
        # pose: the kinematics of eq. (1) with the velocities at both ends of the step (trapezoid)
        k0 = kinematics(x[2], x[3], x[4], self.p.d)
        k1 = kinematics(x[2] + 0.5 * h * (x[4] + w_new), v_new, w_new, self.p.d)
        self.acc = ((v_new - x[3]) / h, (w_new - x[4]) / h)
        self.x = [x[0] + 0.5 * h * (k0[0] + k1[0]), x[1] + 0.5 * h * (k0[1] + k1[1]), x[2] + 0.5 * h * (x[4] + w_new),
                  v_new, w_new]

    def _plausible(self, tm: dict, w: dict, h: float) -> None:
        """A wheel that stands while its drive is commanded at least ``stall_torque`` [N m] for
        ``stall_time`` [s]: one warning naming the drive (a drive that does not apply torque:
        not in torque mode, disabled, or a stand-in that ignores torque)."""
        lo, span = self.stall
        for n in self.nodes:
            if abs(tm[n]) >= lo and abs(w[n]) < 1e-3:
                self.stalled[n] = self.stalled.get(n, 0.0) + h
                if self.stalled[n] >= span and n not in self.stall_warned:
                    self.stall_warned.add(n)
                    logger.warning("%s: %s: commanded %.3g N m or more for %g s and its wheel did not move (is it "
                                   "applying torque?)", self.name, self.drive_name(n), lo, span)
            else:
                self.stalled[n] = 0.0

    # -- a transport's part ------------------------------------------------------------------
    def drive_name(self, node) -> str:
        return f"drive {node} ({self.side[node]} wheel)"

    def _startup(self) -> None:
        raise NotImplementedError

    def _exchange(self, motor_torques: dict) -> dict:
        raise NotImplementedError


class Body:
    """The robot on its wheels, for simulated drives: motor torques in, motor velocities out."""

    def __init__(self, robot: RobotParams, dt: float, x0, gear_ratio=1.0, direction=(1, 1),
                 wheel_inertia: float = 0.0, wheel_friction: float = 0.0):
        self.robot, self.dt, self.x = robot, dt, tuple(x0)
        self.gear, self.direction = float(gear_ratio), tuple(direction)
        self.J_w, self.b_w = wheel_inertia, wheel_friction

    def step(self, tm_r: float, tm_l: float) -> tuple[float, float]:
        """One step with the two motor torques [N m]; the motors' velocities [rev/s] after it."""
        t_r, t_l = tm_r * self.gear * self.direction[0], tm_l * self.gear * self.direction[1]
        if self.J_w == 0.0 and self.b_w == 0.0:
            self.x = plant_step(self.x, robot_force(t_r, t_l, self.robot), self.dt, self.robot)
        else:
            self.x = rk4(wheeled_derivative, self.x, self.dt, t_r, t_l, self.robot, self.J_w, self.b_w)
        wr, wl = wheel_speeds(self.x[3], self.x[4], self.robot)
        return (wr / (2.0 * math.pi) * self.gear * self.direction[0],
                wl / (2.0 * math.pi) * self.gear * self.direction[1])


def serve_simulated_pair(kind: str, make, argv=None, default_nodes=(0, 1), extra=None) -> int:
    """``python -m bridges.<drive>.sim``: a simulated drive pair in a process of its own, on a
    real bus, until SIGINT or SIGTERM. ``make(bus, args)`` builds the pair (it has ``close()``);
    ``extra(parser)`` adds the drive's own options. Prints ``<kind> sim: nodes R, L on I:C``
    once the pair is on the bus (``--boot-delay``: after that many seconds, as a drive that is
    powered later)."""
    import argparse
    import signal
    import sys
    import threading

    import can

    ap = argparse.ArgumentParser(description=f"Serve a simulated {kind} pair (and its robot) on a CAN bus")
    ap.add_argument("--interface", default="socketcan")
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument("--nodes", type=int, nargs=2, default=default_nodes, metavar=("RIGHT", "LEFT"))
    ap.add_argument("--x0", type=float, nargs=5, default=(0.0, 0.0, 0.0, 0.0, 0.0))
    ap.add_argument("--fault-at", type=float, help="inject a fault at this simulated time [s]")
    ap.add_argument("--fault-node", type=int)
    ap.add_argument("--boot-delay", type=float, default=0.0, help="seconds before the drives appear on the bus")
    if extra is not None:
        extra(ap)
    args = ap.parse_args(argv)
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    if stop.wait(args.boot_delay):
        return 0
    try:
        bus = can.Bus(interface=args.interface, channel=args.channel)
    except Exception as exc:
        print(f"{kind} sim: CAN bus {args.interface}:{args.channel} could not be opened: {exc}", file=sys.stderr)
        return 2
    sim = make(bus, args)
    print(f"{kind} sim: nodes {args.nodes[0]}, {args.nodes[1]} on {args.interface}:{args.channel}", flush=True)
    stop.wait()
    sim.close()
    return 0
