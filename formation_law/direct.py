"""The whole formation stepped directly in Python, without FMI.

Same sample-and-hold semantics as the co-simulation: at each communication point t_k every
output is evaluated (in the feedthrough order cart -> robots root to leaves), then every part
advances to t_k + h with its inputs held. Used as an independent path for tests and as the
"without FMI" side of the benchmark.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from .attack import Attacker
from .aux import AuxDetector
from .cart import cart_step, cart_velocity
from .control import FOLLOWER, LEADER, ControllerObserver, ControllerParams
from .params import AttackParams, AuxParams, CartProfile, RobotParams
from .robot import acceleration, follower_pose_at, plant_step, separation_bearing


@dataclass(frozen=True)
class InitialErrors:
    """Initial formation and observer errors (the thesis gives none: NOTES)."""

    leader: tuple = (-0.3, 0.2, 0.05)  # (dX, dY, dtheta) from the cart's start
    separation: float = 0.1  # dL [m] of every follower
    bearing: float = math.radians(5.0)  # dPsi [rad]
    heading: float = 0.05  # dtheta [rad]
    observer: tuple = (0.02, -0.02, 0.01, 0.01, -0.01)  # x_hat(0) - y(0)


def initial_poses(parents, geometry, robot: RobotParams, errors: InitialErrors, cart0=(0.0, 0.0, 0.0)):
    """Initial global (X, Y, theta) of every robot; parents[i] = index of i's leader (-1: root);
    ``geometry``: every follower's, or a list of each robot's (formation_law.layout)."""
    poses = [None] * len(parents)
    for i in topological_order(parents):
        if parents[i] < 0:
            poses[i] = (cart0[0] + errors.leader[0], cart0[1] + errors.leader[1], cart0[2] + errors.leader[2])
        else:
            g = geometry[i] if isinstance(geometry, list | tuple) else geometry
            lp = poses[parents[i]]
            poses[i] = follower_pose_at(lp, g.L_d + errors.separation, g.psi_d + errors.bearing,
                                        lp[2] + errors.heading, robot)
    return poses


def initial_states(parents, geometry, robot: RobotParams, errors: InitialErrors):
    """Per robot (x0, z0): plant state (X, Y, theta, v, w) at rest and the controller-observer
    state (x_hat (5), theta_R_hat) = measured state + observer error, theta_R_hat = theta_hat."""
    poses = initial_poses(parents, geometry, robot, errors)
    out = []
    for i, par in enumerate(parents):
        x0 = (*poses[i], 0.0, 0.0)
        if par < 0:
            y0 = x0
        else:
            y0 = (*separation_bearing(poses[par], x0, robot), x0[2], 0.0, 0.0)
        xh = tuple(a + b for a, b in zip(y0, errors.observer))
        out.append((x0, (*xh, xh[2])))
    return out


def topological_order(parents):
    """Indices with every leader before its followers; raises on a cycle or a bad index."""
    n = len(parents)
    children = [[] for _ in range(n)]
    roots = []
    for i, p in enumerate(parents):
        if p < 0:
            roots.append(i)
        elif p >= n or p == i:
            raise ValueError(f"robot {i}: leader index {p} out of range 0..{n - 1}")
        else:
            children[p].append(i)
    order, stack = [], list(reversed(roots))
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(reversed(children[i]))
    if len(order) != n:
        raise ValueError("formation: the leader relation has a cycle (not a spanning tree)")
    return order


@dataclass
class Robot:
    role: str
    parent: int
    x: tuple
    ctrl: ControllerObserver
    attacker: Attacker
    aux: AuxDetector
    out: dict = field(default_factory=dict)


class DirectFormation:
    """N robots on a spanning tree, one cart, every part stepped directly."""

    def __init__(self, parents, attacks=None, robot=RobotParams(), ctrl: ControllerParams | None = None,
                 ctrl_overrides=None, aux=AuxParams(), cart=CartProfile(), errors=InitialErrors(), geometries=None):
        """``geometries``: each robot's geometry to its leader (formation_law.layout), else every
        follower's is the controller parameters'."""
        self.parents = list(parents)
        self.order = topological_order(self.parents)
        self.cart_p, self.robot_p = cart, robot
        self.cart = (0.0, 0.0, 0.0)
        base = ctrl or ControllerParams(robot=robot)
        states = initial_states(self.parents, list(geometries) if geometries else base.geometry, robot, errors)
        self.robots = []
        for i, par in enumerate(self.parents):
            role = LEADER if par < 0 else FOLLOWER
            cp = (ctrl_overrides or {}).get(i, base)
            if geometries and par >= 0:
                cp = replace(cp, geometry=geometries[i])
            x0, z0 = states[i]
            att = (attacks or {}).get(i, AttackParams())
            self.robots.append(Robot(role, par, x0, ControllerObserver(role, cp, z0),
                                     Attacker(att, robot), AuxDetector(aux, robot)))

    def evaluate(self, t: float) -> None:
        """All outputs at t (feedthrough order)."""
        vr, wr = cart_velocity(t, self.cart_p)
        cart_ref = (*self.cart, vr, wr, 0.0, 0.0)
        for i in self.order:
            rb = self.robots[i]
            x = rb.x
            if rb.role == LEADER:
                true_s = (*x, 0.0, 0.0)
                lp = (0.0, 0.0, 0.0)
                ref = cart_ref
            else:
                lead = self.robots[rb.parent]
                lp = lead.x[:3]
                true_s = (*x, *separation_bearing(lp, x, self.robot_p))
                ref = (lead.x[2], lead.x[3], lead.x[4], *lead.out["acc"])
            s = rb.attacker.sensors(t, true_s, lp)
            y = s[:5] if rb.role == LEADER else (s[5], s[6], s[2], s[3], s[4])
            ev = rb.ctrl.evaluate(y, ref)
            tau_plant = rb.attacker.torque(t, ev["tau_cmd"])
            acc = acceleration(x[3], x[4], *tau_plant, self.robot_p)
            rb.out = {"true_sensors": true_s, "y": y, "ref": ref, "ev": ev, "tau_plant": tau_plant, "acc": acc}

    def step(self, t: float, h: float) -> None:
        self.evaluate(t)
        for rb in self.robots:
            o = rb.out
            ev = o["ev"]
            rb.aux.step(t, h, o["acc"], ev["tau_cmd"], rb.ctrl.z[3:5])
            rb.ctrl.step(t, h, o["y"], o["ref"], ev)
            rb.attacker.step(t, h, ev["tau_cmd"], o["true_sensors"])
            rb.x = plant_step(rb.x, o["tau_plant"], h, self.robot_p)
        self.cart = cart_step(self.cart, t, h, self.cart_p)
