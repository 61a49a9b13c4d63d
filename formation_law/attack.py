"""Attack models: actuator false-data injection (Paper I eq. 17) and the covert attack
(Paper II eqs. 8-14: actuator attack plus sensors replaced by a virtual copy of the robot).

The attacker sits on two channels of one robot: actuator (controller -> plant torque) and
sensor (plant -> controller measurements). Sensor vector: (X, Y, theta, v, w, L, Psi).
"""

from __future__ import annotations

import math

from .params import AttackParams, RobotParams
from .robot import plant_step, separation_bearing

OFF, FDI, COVERT = 0, 1, 2


def actuator_attack(t: float, p: AttackParams) -> tuple[float, float]:
    """w(t) = offset + amp sin(freq t + phase) per channel on onset <= t < onset + duration."""
    if p.mode == OFF or not (p.onset <= t < p.onset + p.duration):
        return (0.0, 0.0)
    return (p.offset_v + p.amp_v * math.sin(p.freq_v * t + p.phase_v),
            p.offset_w + p.amp_w * math.sin(p.freq_w * t + p.phase_w))


def sensor_attack_active(t: float, p: AttackParams) -> bool:
    return p.mode == COVERT and p.sensor_onset <= t < p.sensor_onset + p.sensor_duration


class Attacker:
    """Stateful attacker: holds the virtual robot of the covert attack (eq. 11)."""

    def __init__(self, p: AttackParams, robot: RobotParams, leader_robot: RobotParams | None = None,
                 held: bool = False):
        self.p, self.robot = p, robot
        self.leader_robot = leader_robot or robot
        self.virtual = None  # (X, Y, theta, v, w) of the virtual robot, once started
        # held (portable mode): the attacker's outputs reach the plant and the controller one
        # step late, so the plant's torque now is the command of the previous step and a true
        # separation is measured a step before it is reported; the virtual robot mimics both
        self.held = held
        self.prev = None  # held: (command, leader pose, virtual state) of the previous step

    def get_state(self) -> dict:
        return {"virtual": None if self.virtual is None else list(self.virtual),
                "prev": None if self.prev is None else [list(x) if x is not None else None for x in self.prev]}

    def set_state(self, s: dict) -> None:
        self.virtual = None if s["virtual"] is None else tuple(s["virtual"])
        self.prev = None if s["prev"] is None else tuple(tuple(x) if x is not None else None for x in s["prev"])

    def torque(self, t: float, tau_cmd) -> tuple[float, float]:
        """Torque reaching the plant: commanded plus the actuator attack."""
        w = actuator_attack(t, self.p)
        return (tau_cmd[0] + w[0], tau_cmd[1] + w[1])

    def sensors(self, t: float, true_sensors, leader_pose) -> tuple:
        """What the controller reads: the true sensors, or the virtual robot's (eq. 13)."""
        if not sensor_attack_active(t, self.p):
            return tuple(true_sensors)
        xv = self.virtual if self.virtual is not None else tuple(true_sensors[:5])
        if self.held:  # the separation the plant reports now was measured a step ago
            if self.prev is None or self.prev[2] is None:
                return (*xv, *true_sensors[5:7])
            L, psi = separation_bearing(self.prev[1], self.prev[2], self.leader_robot)
            return (*xv, L, psi)
        L, psi = separation_bearing(leader_pose, xv, self.leader_robot)
        return (*xv, L, psi)

    def step(self, t: float, h: float, tau_cmd, true_sensors, leader_pose=None) -> None:
        """Advance the virtual robot, driven by the commanded torque (eq. 11): held, by the
        command the plant receives during this step (the previous one)."""
        drive = tuple(tau_cmd)
        if self.held:
            drive = self.prev[0] if self.prev is not None else (0.0, 0.0)
        before = None
        if sensor_attack_active(t, self.p):
            if self.virtual is None:
                self.virtual = tuple(true_sensors[:5])  # starts from the true state (NOTES)
            before = self.virtual
            self.virtual = plant_step(self.virtual, drive, h, self.robot)
        else:
            self.virtual = None
        if self.held:
            self.prev = (tuple(tau_cmd), tuple(leader_pose) if leader_pose is not None else None, before)
