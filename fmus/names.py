"""The names of this project's components and signals, defined once. The FMU variable tables
(``fmus/sources``), the formation wiring (``orchestrator/model/formation.py``) and the analysis use
these; each variable's unit and description stay in its FMU's table.

A robot's components are ``<robot>.<role>`` (``leader.plant``, ``f1.ctrl``); variables are
FMI-style structured names (``pose.x``, ``torque.tau_v``).
"""

# -- components -------------------------------------------------------------------------------
PLANT, CTRL, AUX, ATTACKER = "plant", "ctrl", "aux", "attacker"
CART = "cart"
ROLES = (PLANT, CTRL, AUX, ATTACKER)


def component(robot: str, role: str) -> str:
    """The component ``role`` of ``robot``: ``component("f1", CTRL) == "f1.ctrl"``."""
    return f"{robot}.{role}"


def robot_of(component_name: str, role: str = PLANT) -> str | None:
    """The robot of a component name of that role, else None."""
    suffix = f".{role}"
    return component_name[: -len(suffix)] if component_name.endswith(suffix) else None


# -- the FMU's files ---------------------------------------------------------------------------
def pythonfmu_library(model: str) -> str:
    """pythonfmu's library in an FMU whose ``binaries/linux64/<model>.so`` is this project's
    loader (fmus/loader.c), beside it."""
    return f"{model}_pythonfmu.so"


# -- the plant (and the cart: pose, velocity, acceleration) -------------------------------------
POSE = ("pose.x", "pose.y", "pose.theta")
VEL = ("vel.v", "vel.w")
ACC = ("acc.v_dot", "acc.w_dot")
STATE = POSE + VEL
SEP = ("sep.L", "sep.psi")  # separation and bearing to the leader
TORQUE = ("torque.tau_v", "torque.tau_w")
LEADER_POSE = ("leader_pose.x", "leader_pose.y", "leader_pose.theta")
WHEELS = ("wheel.omega_r", "wheel.omega_l")

# -- the attacker: between controller and plant, both channels -----------------------------------
TAU_IN = ("tau_in.tau_v", "tau_in.tau_w")
TAU_OUT = ("tau_out.tau_v", "tau_out.tau_w")
SENSOR_CHANNELS = ("x", "y", "theta", "v", "w", "L", "psi")
SENSOR_IN = tuple(f"sensor_in.{c}" for c in SENSOR_CHANNELS)
SENSOR_OUT = tuple(f"sensor_out.{c}" for c in SENSOR_CHANNELS)
ATTACK_SIGNALS = ("attack.w_v", "attack.w_w", "attack.sensor_active")

# -- the controller-observers ----------------------------------------------------------------------
Y_LEADER = ("y.x", "y.y", "y.theta", "y.v", "y.w")  # what a leader's controller measures
Y_FOLLOWER = ("y.L", "y.psi", "y.theta", "y.v", "y.w")  # a follower's
CART_REF = ("cart.x", "cart.y", "cart.theta", "cart.v", "cart.w", "cart.v_dot", "cart.w_dot")
LEADER_REF = ("leader.theta", "leader.v", "leader.w", "leader.v_dot", "leader.w_dot")
VEL_HAT = ("vel_hat.v", "vel_hat.w")
ACC_HAT = ("acc_hat.v_dot", "acc_hat.w_dot")
RESIDUAL_NORM, ALARM, ALARM_TIME = "residual.norm", "alarm", "alarm_time"
NN_NORM, MITIGATION = "nn.w_norm", "mitigation.active"

# -- the auxiliary detector -----------------------------------------------------------------------
AUX_ACC = ("acc.v_dot", "acc.w_dot")  # the true acceleration (from the plant)
TAU_HAT = ("tau_hat.v", "tau_hat.w")  # the commanded torque (from the controller)
AUX_VEL_HAT = ("vel_hat.v", "vel_hat.w")  # the estimated velocity (from the controller)
