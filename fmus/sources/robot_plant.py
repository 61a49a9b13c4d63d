"""Robot plant FMU: Paper I eq. (1) integrated in global coordinates (RK4, torque held).

A follower's plant also outputs the separation and bearing to its leader (eq. 3), measured
from the leader's pose (input) as NOTES reads eq. (4).
"""

from fmus import names
from fmus.slave import In, LawSlave, Out, P
from fmus.sources.common import finite, from_values, portable_params, robot_params
from formation_law.params import RobotParams
from formation_law.robot import acceleration, plant_step, separation_bearing, wheel_speeds

TAU, LEADER_POSE, STATE = names.TORQUE, names.LEADER_POSE, names.STATE


class RobotPlant(LawSlave):
    SPLIT, COMPUTE_BEFORE_ADVANCE = True, False
    DESCRIPTION = "Nonholonomic dynamic robot (Paper I eq. 1) with separation-bearing sensing (eq. 3)"
    VARS = [
        *robot_params(),
        *portable_params(),
        P("leader.d", 0.4, "m", "the leader's axle-to-controlled-point distance (for L, Psi)"),
        P("init.x", 0.0, "m", "initial X of the controlled point"),
        P("init.y", 0.0, "m", "initial Y of the controlled point"),
        P("init.theta", 0.0, "rad", "initial heading"),
        P("init.v", 0.0, "m/s", "initial linear velocity"),
        P("init.w", 0.0, "rad/s", "initial angular velocity"),
        In("torque.tau_v", 0.0, "N", "linear force input (transformed torque, eq. 1)"),
        In("torque.tau_w", 0.0, "N.m", "angular torque input (eq. 1)"),
        In("leader_pose.x", 0.0, "m", "leader controlled point X (followers)"),
        In("leader_pose.y", 0.0, "m", "leader controlled point Y (followers)"),
        In("leader_pose.theta", 0.0, "rad", "leader heading (followers)"),
        Out("pose.x", 0.0, "m", "X of the controlled point"),
        Out("pose.y", 0.0, "m", "Y of the controlled point"),
        Out("pose.theta", 0.0, "rad", "heading (not wrapped)"),
        Out("vel.v", 0.0, "m/s", "linear velocity"),
        Out("vel.w", 0.0, "rad/s", "angular velocity"),
        Out("acc.v_dot", 0.0, "m/s2", "true linear acceleration M^-1 (tau - F(V))", depends=TAU),
        Out("acc.w_dot", 0.0, "rad/s2", "true angular acceleration", depends=TAU),
        Out("sep.L", 0.0, "m", "separation to the leader's axle centre", depends=LEADER_POSE),
        Out("sep.psi", 0.0, "rad", "bearing in the leader's frame, (-pi, pi]", depends=LEADER_POSE),
        Out("wheel.omega_r", 0.0, "rad/s", "right wheel angular velocity"),
        Out("wheel.omega_l", 0.0, "rad/s", "left wheel angular velocity"),
    ]
    # the acceleration waits for the torque, the separation only for the leader's pose
    PARTS = {"acc": ("compute_acc", TAU, names.ACC), "sep": ("compute_sep", LEADER_POSE, names.SEP)}
    SLOTS = {"tau": TAU, "lp": LEADER_POSE, "state": STATE, "acc": names.ACC, "sep": names.SEP,
             "wheels": names.WHEELS}

    def setup(self):
        v = self.v
        self.p = from_values(RobotParams, v, "robot")
        self.leader_p = RobotParams(d=v["leader.d"])
        self.x = tuple(v[n] for n in ("init.x", "init.y", "init.theta", "init.v", "init.w"))

    def compute(self, t):
        self.compute_state(t)
        self.compute_acc(t)
        self.compute_sep(t)

    def compute_acc(self, t):
        x, fv = self.x, self.fv
        tau = fv[self.S.tau]
        fv[self.S.acc] = acceleration(x[3], x[4], tau[0], tau[1], self.p)

    def compute_sep(self, t):
        fv, S = self.fv, self.S
        fv[S.sep] = separation_bearing(fv[S.lp], self.x, self.leader_p)

    def compute_state(self, t):
        x, fv, S = self.x, self.fv, self.S
        fv[S.state] = x
        fv[S.wheels] = wheel_speeds(x[3], x[4], self.p)
        finite(x[0] + x[1] + x[3] + x[4], f"plant '{self.instance_name}' state")

    def advance(self, t, h):
        tau = self.fv[self.S.tau]
        finite(tau[0] + tau[1], f"plant '{self.instance_name}' torque input")
        self.x = plant_step(self.x, tau, h, self.p)

    def model_state(self):
        return list(self.x)

    def restore_model_state(self, s):
        self.x = tuple(s)
