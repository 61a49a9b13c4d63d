"""Controller-observer FMUs (leader and follower role): observer-based backstepping control
(Paper I eqs. 18-32), residual threshold detector (Corollary 1) and FLNN mitigation
(eqs. 38-49). A thin adapter over :class:`formation_law.control.ControllerObserver`.
"""

import math

from fmus.slave import In, LawSlave, Out, P, array
from fmus.sources.common import finite, from_values, gain_params, portable_params, robot_params
from formation_law.control import LEADER, ControllerObserver, ControllerParams
from formation_law.params import ControlGains, DetectorParams, FLNNParams, FormationGeometry, RobotParams

XH = tuple(f"x_hat[{i}]" for i in range(1, 6))
RES = tuple(f"residual[{i}]" for i in range(1, 6))
TRK = tuple(f"track.e[{i}]" for i in range(1, 4))


def _shared_vars(y_names, ref_names, state_doc):
    deps = y_names + ref_names
    return [
        *robot_params(),
        *gain_params(),
        *portable_params(*((f"io.delay_y[{i}]", f"portable mode: measured channel {i} ({state_doc[i - 1]}) "
                             "is this many steps old when it arrives") for i in range(1, 6)),
                         ("io.delay_tau", "portable mode: the torque reaching the plant is that of the "
                          "evaluation this many steps ago")),
        P("detector.threshold", 0.01, "", "residual-norm threshold delta (Corollary 1)"),
        P("detector.arm_time", 10.0, "s", "the detector is armed from this time on"),
        P("mitigation.enable", False, "", "switch the FLNN mitigation on after an alarm"),
        P("mitigation.delay", 5.0, "s", "delay from the alarm to the mitigation"),
        P("nn.F", 10.0, "", "FLNN learning gain F (F I)"),
        P("nn.kappa", 0.1, "", "FLNN leakage kappa"),
        P("nn.l_mit1", 1.0, "1/s", "L_mit = M diag(l_mit1, l_mit2)"),
        P("nn.l_mit2", 1.0, "1/s", "L_mit = M diag(l_mit1, l_mit2)"),
        P("nn.n_hidden", 10, "", "number of sigmoid basis functions"),
        P("nn.seed", 1, "", "seed of the fixed random input weights"),
        P("nn.input_weight_scale", 1.0, "", "std of the fixed input weights"),
        P("nn.position_scale", 100.0, "m", "normalisation of positions in the NN input"),
        *array("init.x_hat", 5, P, start=0.0, description="initial observer state", names=state_doc),
        P("init.theta_R", 0.0, "rad", "initial observer reference orientation theta_R_hat"),
        *(In(n, 0.0, u, d) for n, u, d in y_names_doc(y_names)),
        *(In(n, 0.0, u, d) for n, u, d in ref_names_doc(ref_names)),
        Out("torque.tau_v", 0.0, "N", "commanded force tau_hat - tau_mit", depends=deps),
        Out("torque.tau_w", 0.0, "N.m", "commanded torque tau_hat - tau_mit", depends=deps),
        Out("tau_hat.v", 0.0, "N", "observer-based control tau_hat (eq. 31)", depends=deps),
        Out("tau_hat.w", 0.0, "N.m", "observer-based control tau_hat (eq. 31)", depends=deps),
        *array("x_hat", 5, Out, start=0.0, description="observer state", names=state_doc),
        Out("theta_R_hat", 0.0, "rad", "observer reference orientation (eq. 21/22)"),
        Out("vel_hat.v", 0.0, "m/s", "estimated linear velocity"),
        Out("vel_hat.w", 0.0, "rad/s", "estimated angular velocity"),
        Out("acc_hat.v_dot", 0.0, "m/s2", "observer's linear acceleration", depends=deps),
        Out("acc_hat.w_dot", 0.0, "rad/s2", "observer's angular acceleration", depends=deps),
        *array("residual", 5, Out, start=0.0, description="residual x_hat - y (eq. 19)", names=state_doc,
               depends=y_names),
        Out("residual.norm", 0.0, "", "Euclidean norm of the residual", depends=y_names),
        Out("alarm", False, "", "residual detector alarm (latched)", type="Boolean"),
        Out("alarm_time", -1.0, "s", "time of the alarm, -1 if none"),
        Out("mitigation.active", False, "", "FLNN mitigation switched on", type="Boolean"),
        Out("nn.w_norm", 0.0, "", "Frobenius norm of the FLNN weights W_hat"),
        Out("nn.tau_mit_v", 0.0, "N", "mitigation tau_mit (eq. 39)", depends=deps),
        Out("nn.tau_mit_w", 0.0, "N.m", "mitigation tau_mit (eq. 39)", depends=deps),
        *array("track.e", 3, Out, start=0.0, description="observer position tracking error (eq. 20)",
               depends=deps),
        Out("track.e_norm", 0.0, "", "norm of the tracking error (e1..e3 of eq. 20, e4, e5 of eq. 28)",
            depends=y_names),
        Out("vc.v", 0.0, "m/s", "control velocity v_c_hat (eq. 26/27)", depends=ref_names),
        Out("vc.w", 0.0, "rad/s", "control velocity w_c_hat (eq. 26/27)", depends=ref_names),
    ]


_DOC = {
    "y.x": ("m", "measured X"), "y.y": ("m", "measured Y"), "y.theta": ("rad", "measured heading"),
    "y.v": ("m/s", "measured linear velocity"), "y.w": ("rad/s", "measured angular velocity"),
    "y.L": ("m", "measured separation to the leader"), "y.psi": ("rad", "measured bearing to the leader"),
    "cart.x": ("m", "reference cart X_r"), "cart.y": ("m", "reference cart Y_r"),
    "cart.theta": ("rad", "reference cart theta_r"), "cart.v": ("m/s", "reference cart v_r"),
    "cart.w": ("rad/s", "reference cart w_r"), "cart.v_dot": ("m/s2", "dv_r/dt"),
    "cart.w_dot": ("rad/s2", "dw_r/dt"),
    "leader.theta": ("rad", "leader heading (Assumption 6)"), "leader.v": ("m/s", "leader linear velocity"),
    "leader.w": ("rad/s", "leader angular velocity"), "leader.v_dot": ("m/s2", "leader linear acceleration"),
    "leader.w_dot": ("rad/s2", "leader angular acceleration"),
}


def y_names_doc(names):
    return [(n, *_DOC[n]) for n in names]


ref_names_doc = y_names_doc


class _Controller(LawSlave):
    SPLIT = True  # advance reads compute's evaluation: COMPUTE_BEFORE_ADVANCE stays True
    ROLE = LEADER
    Y: tuple = ()
    REF: tuple = ()

    @classmethod
    def slots(cls):
        return {"y": cls.Y, "ref": cls.REF, "tau": ("torque.tau_v", "torque.tau_w"),
                "tau_hat": ("tau_hat.v", "tau_hat.w"),
                "x_hat": XH, "theta_R": "theta_R_hat", "vel_hat": ("vel_hat.v", "vel_hat.w"),
                "acc_hat": ("acc_hat.v_dot", "acc_hat.w_dot"), "res": RES, "norm": "residual.norm",
                "alarm": "alarm", "alarm_time": "alarm_time", "mit": "mitigation.active", "w_norm": "nn.w_norm",
                "tau_mit": ("nn.tau_mit_v", "nn.tau_mit_w"), "trk": TRK, "e_norm": "track.e_norm",
                "vc": ("vc.v", "vc.w")}

    def setup(self):
        v = self.v
        p = ControllerParams(
            robot=from_values(RobotParams, v, "robot"),
            gains=from_values(ControlGains, v, "gain"),
            geometry=from_values(FormationGeometry, v, "geom"),
            detector=from_values(DetectorParams, v, "detector"),
            flnn=from_values(FLNNParams, v, "nn", enable=v["mitigation.enable"], delay=v["mitigation.delay"]),
        )
        self.co = ControllerObserver(self.ROLE, p, (*(v[f"init.x_hat[{i}]"] for i in range(1, 6)),
                                                    v["init.theta_R"]),
                                     delay_y=[v[f"io.delay_y[{i}]"] for i in range(1, 6)], delay_tau=v["io.delay_tau"])
        self.out = None
        self._w_seen = None

    def compute(self, t):
        co, fv, S = self.co, self.fv, self.S
        y, ref = fv[S.y], fv[S.ref]
        o = co.evaluate(y, ref)
        self.out = (y, ref, o)
        terms = o["terms"]
        fv[S.tau] = o["tau_cmd"]
        fv[S.tau_hat] = terms.tau
        self.compute_state(t)
        fv[S.acc_hat] = o["acc_hat"]
        fv[S.res] = o["residual"]
        fv[S.norm] = o["residual_norm"]
        fv[S.tau_mit] = o["tau_mit"]
        fv[S.trk] = terms.e
        e = (*terms.e, *o["ec"])
        fv[S.e_norm] = math.sqrt(sum(a * a for a in e))
        fv[S.vc] = terms.vc
        finite(o["tau_cmd"][0] + o["tau_cmd"][1], f"controller '{self.instance_name}' torque")

    def compute_state(self, t):
        co, fv, S = self.co, self.fv, self.S
        z = co.z
        fv[S.x_hat] = z[:5]
        fv[S.theta_R] = z[5]
        fv[S.vel_hat] = z[3:5]
        fv[S.alarm] = co.alarm_time >= 0.0
        fv[S.alarm_time] = co.alarm_time
        fv[S.mit] = co.mitigating
        if co.W is not self._w_seen:  # the weights change only while mitigating
            self._w_seen, fv[S.w_norm] = co.W, float((co.W ** 2).sum() ** 0.5)

    def held_start(self):
        self.co.start_delayed(self.out[2])

    def advance(self, t, h):
        y, ref, o = self.out
        self.co.step(t, h, y, ref, o)

    def model_state(self):
        return self.co.get_state()

    def restore_model_state(self, s):
        self.co.set_state(s)
