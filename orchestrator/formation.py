"""Generate the system of a formation of N robots on a spanning tree.

Per robot: plant, controller-observer (leader or follower role), auxiliary detector and
attacker; plus the reference cart. Component names: ``cart``, ``<robot>.plant``,
``<robot>.ctrl``, ``<robot>.aux``, ``<robot>.attacker``; robots are ``leader`` (the root)
and ``f1`` .. ``f<N-1>``.
"""

from __future__ import annotations

from pathlib import Path

from formation_law.direct import InitialErrors, initial_states, topological_order
from formation_law.params import FormationGeometry, RobotParams

from .core.errors import SystemDescriptionError
from .core.system import System

ACCEL_SOURCES = ("true", "estimate")
TOPOLOGIES = ("right-wing", "chain", "star", "tree")


def tree_parents(n: int, topology: str = "right-wing", branching: int = 2) -> list[int]:
    """Leader index of each robot (-1 for the root).

    right-wing / chain: each robot follows the previous one (the thesis's formation is the
    3-robot right wing); star: everyone follows the leader; tree: complete k-ary tree.
    """
    if n < 1:
        raise SystemDescriptionError(f"formation: need at least 1 robot, got {n}")
    if topology in ("right-wing", "chain"):
        return [-1] + list(range(n - 1))
    if topology == "star":
        return [-1] + [0] * (n - 1)
    if topology == "tree":
        if branching < 1:
            raise SystemDescriptionError(f"formation: branching must be >= 1, got {branching}")
        return [-1] + [(i - 1) // branching for i in range(1, n)]
    raise SystemDescriptionError(f"formation: unknown topology {topology!r} (expected one of {TOPOLOGIES})")


def tree_depth(parents) -> int:
    depth = [0] * len(parents)
    for i in topological_order(parents):
        depth[i] = 0 if parents[i] < 0 else depth[parents[i]] + 1
    return max(depth)


def robot_names(parents) -> list[str]:
    return ["leader" if p < 0 else f"f{i}" for i, p in enumerate(parents)]


def formation_system(parents, fmu_dir, *, name: str = "formation", accel_source: str = "true",
                     robot_params: dict | None = None, errors: InitialErrors = InitialErrors(),
                     geometry: FormationGeometry = FormationGeometry()) -> System:
    """The system for robots on the tree ``parents`` with FMUs from ``fmu_dir``.

    ``accel_source``: what a leader forwards as its acceleration (Assumption 6): its true
    acceleration (plant) or its observer's estimate (NOTES offers both).
    """
    if accel_source not in ACCEL_SOURCES:
        raise SystemDescriptionError(f"accel_source: expected one of {ACCEL_SOURCES}, got {accel_source!r}")
    roots = [i for i, p in enumerate(parents) if p < 0]
    if len(roots) != 1:
        raise SystemDescriptionError(f"formation: need exactly one leader (root), got {len(roots)}")
    fmu_dir = Path(fmu_dir)
    rp = RobotParams(**(robot_params or {}))
    states = initial_states(parents, geometry, rp, errors)
    names = robot_names(parents)
    sysm = System(name, {}, [], {"parents": list(parents), "robots": names, "accel_source": accel_source})
    fmu = {m: str(fmu_dir / f"{m}.fmu") for m in
           ("RobotPlant", "LeaderController", "FollowerController", "AuxDetector", "ReferenceCart", "Attacker")}
    sysm.add("cart", fmu["ReferenceCart"])
    robot_p = {f"robot.{k}": v for k, v in (robot_params or {}).items()}
    for i, par in enumerate(parents):
        r = names[i]
        leader = par < 0
        x0, z0 = states[i]
        plant, ctrl, aux, att = f"{r}.plant", f"{r}.ctrl", f"{r}.aux", f"{r}.attacker"
        sysm.add(plant, fmu["RobotPlant"], **robot_p, **dict(zip(
            ("init.x", "init.y", "init.theta", "init.v", "init.w"), x0)), **{"leader.d": rp.d})
        cparams = {**robot_p, **{f"init.x_hat[{j + 1}]": z0[j] for j in range(5)}, "init.theta_R": z0[5]}
        if not leader:
            cparams.update({"geom.L_d": geometry.L_d, "geom.psi_d": geometry.psi_d})
        sysm.add(ctrl, fmu["LeaderController" if leader else "FollowerController"], **cparams)
        sysm.add(aux, fmu["AuxDetector"], **robot_p)
        sysm.add(att, fmu["Attacker"], **robot_p, **{"leader.d": rp.d})
        _wire_channels(sysm, r, leader)
        if leader:
            _wire_cart(sysm, ctrl)
        else:
            _wire_leader(sysm, r, names[par], accel_source)
        _wire_aux(sysm, r)
    return sysm


def _wire_channels(sysm, r, leader):
    plant, ctrl, att = f"{r}.plant", f"{r}.ctrl", f"{r}.attacker"
    # actuator channel: controller -> attacker -> plant
    for c in ("tau_v", "tau_w"):
        sysm.connect((ctrl, f"torque.{c}"), (att, f"tau_in.{c}"))
        sysm.connect((att, f"tau_out.{c}"), (plant, f"torque.{c}"))
    # sensor channel: plant -> attacker -> controller
    for s in ("x", "y", "theta", "v", "w", "L", "psi"):
        src = f"pose.{s}" if s in ("x", "y", "theta") else f"vel.{s}" if s in ("v", "w") else f"sep.{s}"
        sysm.connect((plant, src), (att, f"sensor_in.{s}"))
    ys = ("x", "y", "theta", "v", "w") if leader else ("L", "psi", "theta", "v", "w")
    for s in ys:
        sysm.connect((att, f"sensor_out.{s}"), (ctrl, f"y.{s}"))


def _wire_cart(sysm, ctrl):
    for src, dst in (("pose.x", "x"), ("pose.y", "y"), ("pose.theta", "theta"), ("vel.v", "v"),
                     ("vel.w", "w"), ("acc.v_dot", "v_dot"), ("acc.w_dot", "w_dot")):
        sysm.connect(("cart", src), (ctrl, f"cart.{dst}"))


def _wire_leader(sysm, r, lr, accel_source):
    plant, ctrl, att = f"{r}.plant", f"{r}.ctrl", f"{r}.attacker"
    for s in ("x", "y", "theta"):
        sysm.connect((f"{lr}.plant", f"pose.{s}"), (plant, f"leader_pose.{s}"))
        sysm.connect((f"{lr}.plant", f"pose.{s}"), (att, f"leader_pose.{s}"))
    sysm.connect((f"{lr}.plant", "pose.theta"), (ctrl, "leader.theta"))
    sysm.connect((f"{lr}.plant", "vel.v"), (ctrl, "leader.v"))
    sysm.connect((f"{lr}.plant", "vel.w"), (ctrl, "leader.w"))
    acc_src = (f"{lr}.plant", "acc") if accel_source == "true" else (f"{lr}.ctrl", "acc_hat")
    for c in ("v_dot", "w_dot"):
        sysm.connect((acc_src[0], f"{acc_src[1]}.{c}"), (ctrl, f"leader.{c}"))


def _wire_aux(sysm, r):
    """Auxiliary detector: true acceleration, commanded torque, estimated velocity."""
    plant, ctrl, aux = f"{r}.plant", f"{r}.ctrl", f"{r}.aux"
    for c in ("v_dot", "w_dot"):
        sysm.connect((plant, f"acc.{c}"), (aux, f"acc.{c}"))
    sysm.connect((ctrl, "torque.tau_v"), (aux, "tau_hat.v"))
    sysm.connect((ctrl, "torque.tau_w"), (aux, "tau_hat.w"))
    sysm.connect((ctrl, "vel_hat.v"), (aux, "vel_hat.v"))
    sysm.connect((ctrl, "vel_hat.w"), (aux, "vel_hat.w"))


_POSE_VEL = (("pose.x", "x"), ("pose.y", "y"), ("pose.theta", "theta"), ("vel.v", "v"), ("vel.w", "w"))


def leader_pair_system(fmu_dir, plant_init=None, ctrl_init=None) -> System:
    """The smallest closed loop: cart, leader plant and controller-observer, the torque straight
    to the plant (no attacker, no aux). Components ``cart``, ``plant``, ``ctrl``."""
    fmu_dir = Path(fmu_dir)
    s = System("leader_pair", {}, [])
    s.add("cart", str(fmu_dir / "ReferenceCart.fmu"))
    s.add("plant", str(fmu_dir / "RobotPlant.fmu"), **(plant_init or {}))
    s.add("ctrl", str(fmu_dir / "LeaderController.fmu"), **(ctrl_init or {}))
    for a, b in _POSE_VEL:
        s.connect(("plant", a), ("ctrl", f"y.{b}"))
    for a, b in (*_POSE_VEL, ("acc.v_dot", "v_dot"), ("acc.w_dot", "w_dot")):
        s.connect(("cart", a), ("ctrl", f"cart.{b}"))
    for c in ("tau_v", "tau_w"):
        s.connect(("ctrl", f"torque.{c}"), ("plant", f"torque.{c}"))
    return s
