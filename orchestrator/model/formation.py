"""Generate the system of a formation of N robots on a spanning tree.

Per robot: plant, controller-observer (leader or follower role), auxiliary detector and
attacker; plus the reference cart. Component names: ``cart``, ``<robot>.plant``,
``<robot>.ctrl``, ``<robot>.aux``, ``<robot>.attacker``; robots are ``leader`` (the root)
and ``f1`` .. ``f<N-1>``.
"""

from __future__ import annotations

from pathlib import Path

from cosim_core.errors import SystemDescriptionError
from cosim_core.system import System
from fmus.names import (
    ACC,
    ACC_HAT,
    ATTACKER,
    AUX,
    AUX_ACC,
    AUX_VEL_HAT,
    CART,
    CART_REF,
    CTRL,
    LEADER_POSE,
    LEADER_REF,
    PLANT,
    POSE,
    SENSOR_IN,
    SEP,
    STATE,
    TAU_HAT,
    TAU_IN,
    TAU_OUT,
    TORQUE,
    VEL,
    VEL_HAT,
    Y_FOLLOWER,
    Y_LEADER,
    component,
)
from formation_law.direct import InitialErrors, initial_states, topological_order
from formation_law.params import FormationGeometry, RobotParams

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
                     geometry: FormationGeometry | list = FormationGeometry(), portable: bool = False) -> System:
    """The system for robots on the tree ``parents`` with FMUs from ``fmu_dir``.

    ``geometry``: every follower's separation and bearing to its leader, or a list of each
    robot's (None for the leader; :func:`formation_law.layout.topology_geometries`).

    ``accel_source``: what a leader forwards as its acceleration (Assumption 6): its true
    acceleration (plant) or its observer's estimate (NOTES offers both). ``portable``: every
    component in portable mode, with the delays of :func:`portable_delays`.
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
        plant, ctrl, aux, att = component(r, PLANT), component(r, CTRL), component(r, AUX), component(r, ATTACKER)
        sysm.add(plant, fmu["RobotPlant"], **robot_p, **dict(zip(
            ("init.x", "init.y", "init.theta", "init.v", "init.w"), x0)), **{"leader.d": rp.d})
        cparams = {**robot_p, **{f"init.x_hat[{j + 1}]": z0[j] for j in range(5)}, "init.theta_R": z0[5]}
        if not leader:
            g = geometry[i] if isinstance(geometry, list | tuple) else geometry
            cparams.update({"geom.L_d": g.L_d, "geom.psi_d": g.psi_d})
        sysm.add(ctrl, fmu["LeaderController" if leader else "FollowerController"], **cparams)
        sysm.add(aux, fmu["AuxDetector"], **robot_p)
        sysm.add(att, fmu["Attacker"], **robot_p, **{"leader.d": rp.d})
        _wire_channels(sysm, r, leader)
        if leader:
            _wire_cart(sysm, ctrl)
        else:
            _wire_leader(sysm, r, names[par], accel_source)
        _wire_aux(sysm, r)
        if portable:
            for comp, params in portable_delays(r, leader, attacker=True).items():
                sysm.components[comp].parameters.update(params)
    if portable:
        sysm.components["cart"].parameters["io.portable"] = True
        sysm.annotations["portable"] = True
    return sysm


def portable_delays(r: str, leader: bool, attacker: bool) -> dict:
    """The parameters of robot ``r``'s components in portable mode.

    In portable mode an output that depends on inputs shows at t_k+1 what its component
    computed from the inputs at t_k: each such component on a path adds one step. A plant's
    pose and velocity depend on its state only (no delay); its separation and acceleration
    are a step old. Counting the components on each path (an attacker sits on both channels):

    - the controller reads the pose and velocity a steps old (a = 1 with the attacker), the
      separation and bearing of a follower 1 + a steps old: ``io.delay_y``;
    - the torque the plant receives now is the controller's evaluation of 1 + a steps ago
      (its own held output, then the attacker): ``io.delay_tau``;
    - the acceleration the auxiliary detector receives belongs to the torque input 1 + a
      steps old and to the velocity estimate 1 step old.
    """
    a = 1 if attacker else 0
    y = (a,) * 5 if leader else (1 + a, 1 + a, a, a, a)
    ctrl = {"io.portable": True, "io.delay_tau": 1 + a, **{f"io.delay_y[{i + 1}]": m for i, m in enumerate(y)}}
    out = {component(r, PLANT): {"io.portable": True}, component(r, CTRL): ctrl,
           component(r, AUX): {"io.portable": True, "io.delay_tau_hat": 1 + a, "io.delay_vel_hat": 1}}
    if attacker:
        out[component(r, ATTACKER)] = {"io.portable": True}
    return out


def _wire_channels(sysm, r, leader):
    plant, ctrl, att = (component(r, role) for role in (PLANT, CTRL, ATTACKER))
    # actuator channel: controller -> attacker -> plant
    for tau, tin, tout in zip(TORQUE, TAU_IN, TAU_OUT):
        sysm.connect((ctrl, tau), (att, tin))
        sysm.connect((att, tout), (plant, tau))
    # sensor channel: plant -> attacker -> controller
    for src, sin in zip(STATE + SEP, SENSOR_IN):
        sysm.connect((plant, src), (att, sin))
    for y in Y_LEADER if leader else Y_FOLLOWER:
        sysm.connect((att, f"sensor_out.{y[2:]}"), (ctrl, y))


def _wire_cart(sysm, ctrl):
    for src, dst in zip(STATE + ACC, CART_REF):
        sysm.connect((CART, src), (ctrl, dst))


def _wire_leader(sysm, r, lr, accel_source):
    plant, ctrl, att = (component(r, role) for role in (PLANT, CTRL, ATTACKER))
    lplant = component(lr, PLANT)
    for src, dst in zip(POSE, LEADER_POSE):
        sysm.connect((lplant, src), (plant, dst))
        sysm.connect((lplant, src), (att, dst))
    for src, dst in zip(("pose.theta", *VEL), LEADER_REF[:3]):
        sysm.connect((lplant, src), (ctrl, dst))
    acc = ACC if accel_source == "true" else ACC_HAT
    src = lplant if accel_source == "true" else component(lr, CTRL)
    for a, dst in zip(acc, LEADER_REF[3:]):
        sysm.connect((src, a), (ctrl, dst))


def _wire_aux(sysm, r):
    """Auxiliary detector: true acceleration, commanded torque, estimated velocity."""
    plant, ctrl, aux = (component(r, role) for role in (PLANT, CTRL, AUX))
    for a, dst in zip(ACC, AUX_ACC):
        sysm.connect((plant, a), (aux, dst))
    for tau, dst in zip(TORQUE, TAU_HAT):
        sysm.connect((ctrl, tau), (aux, dst))
    for v, dst in zip(VEL_HAT, AUX_VEL_HAT):
        sysm.connect((ctrl, v), (aux, dst))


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
