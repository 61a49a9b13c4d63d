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

    def __init__(self, p: AttackParams, robot: RobotParams, leader_robot: RobotParams | None = None):
        self.p, self.robot = p, robot
        self.leader_robot = leader_robot or robot
        self.virtual = None  # (X, Y, theta, v, w) of the virtual robot, once started

    def get_state(self) -> dict:
        return {"virtual": None if self.virtual is None else list(self.virtual)}

    def set_state(self, s: dict) -> None:
        self.virtual = None if s["virtual"] is None else tuple(s["virtual"])

    def torque(self, t: float, tau_cmd) -> tuple[float, float]:
        """Torque reaching the plant: commanded plus the actuator attack."""
        w = actuator_attack(t, self.p)
        return (tau_cmd[0] + w[0], tau_cmd[1] + w[1])

    def sensors(self, t: float, true_sensors, leader_pose) -> tuple:
        """What the controller reads: the true sensors, or the virtual robot's (eq. 13)."""
        if not sensor_attack_active(t, self.p):
            return tuple(true_sensors)
        xv = self.virtual if self.virtual is not None else tuple(true_sensors[:5])
        L, psi = separation_bearing(leader_pose, xv, self.leader_robot)
        return (*xv, L, psi)

    def step(self, t: float, h: float, tau_cmd, true_sensors) -> None:
        """Advance the virtual robot, driven by the commanded torque (eq. 11)."""
        if sensor_attack_active(t, self.p):
            if self.virtual is None:
                self.virtual = tuple(true_sensors[:5])  # starts from the true state (NOTES)
            self.virtual = plant_step(self.virtual, tuple(tau_cmd), h, self.robot)
        else:
            self.virtual = None
