"""Auxiliary covert-attack detector FMU (Paper II eqs. 15-28), over
:class:`formation_law.aux.AuxDetector`."""

from fmus import names
from fmus.slave import In, LawSlave, Out, P, array
from fmus.sources.common import from_values, portable_params, robot_params
from formation_law.aux import AuxDetector as AuxModel
from formation_law.aux import aux_residual, aux_tracking_error
from formation_law.params import AuxParams, RobotParams

ACC, TAU, VH = names.AUX_ACC, names.TAU_HAT, names.AUX_VEL_HAT
_NAMES = ["z_lsmd", "z_tsmd", "z_lsmd rate", "z_tsmd rate"]
_AUX_DOC = {
    "m_lsmd": ("kg", "LSMD mass"), "b_lsmd": ("N.s/m", "LSMD damping"), "k_lsmd": ("N/m", "LSMD spring"),
    "J_tsmd": ("kg.m2", "TSMD inertia"), "b_tsmd": ("N.m.s/rad", "TSMD damping"),
    "k_tsmd": ("N.m/rad", "TSMD spring"), "lam": ("1/s", "Lambda_aux (diagonal)"),
    "k_v": ("1/s", "K_v,aux (diagonal)"), "l_aux": ("1/s", "L_aux observer gain (diagonal)"),
    "ref_amp_lsmd": ("m", "reference oscillator amplitude, LSMD"),
    "ref_amp_tsmd": ("rad", "reference oscillator amplitude, TSMD"),
    "threshold": ("", "auxiliary residual-norm threshold"), "arm_time": ("s", "armed from this time on"),
}


class AuxDetector(LawSlave):
    SPLIT, COMPUTE_BEFORE_ADVANCE = True, False  # every output depends on the state only
    DESCRIPTION = "Auxiliary LSMD/TSMD system, tracking controller, observer and covert-attack detector (Paper II)"
    VARS = [
        *robot_params(),
        *portable_params(("io.delay_tau_hat", "portable mode: the acceleration input is that of the torque "
                          "input this many steps ago"),
                         ("io.delay_vel_hat", "portable mode: ... and of the velocity input this many steps ago")),
        *(P(f"aux.{k}", getattr(AuxParams(), k), u, d) for k, (u, d) in _AUX_DOC.items()),
        In("acc.v_dot", 0.0, "m/s2", "TRUE linear acceleration of the robot (the chassis)"),
        In("acc.w_dot", 0.0, "rad/s2", "TRUE angular acceleration of the robot"),
        In("tau_hat.v", 0.0, "N", "commanded force"),
        In("tau_hat.w", 0.0, "N.m", "commanded torque"),
        In("vel_hat.v", 0.0, "m/s", "estimated linear velocity (friction estimate, eq. 26)"),
        In("vel_hat.w", 0.0, "rad/s", "estimated angular velocity"),
        *array("z", 4, Out, start=0.0, description="auxiliary state Z_aux", names=_NAMES),
        *array("z_hat", 4, Out, start=0.0, description="observer state", names=_NAMES),
        *array("z_ref", 2, Out, start=0.0, description="reference oscillator position", names=_NAMES),
        *array("residual", 4, Out, start=0.0, description="auxiliary residual Z_hat - Z", names=_NAMES),
        Out("residual.norm", 0.0, "", "norm of the auxiliary residual"),
        *array("r_aux", 2, Out, start=0.0, description="filtered tracking error (eq. 24)", names=_NAMES),
        Out("alarm", False, "", "auxiliary detector alarm (latched)", type="Boolean"),
        Out("alarm_time", -1.0, "s", "time of the alarm, -1 if none"),
    ]

    SLOTS = {"acc": ACC, "tau": TAU, "vh": VH, "z": tuple(f"z[{i}]" for i in range(1, 5)),
             "z_hat": tuple(f"z_hat[{i}]" for i in range(1, 5)), "z_ref": ("z_ref[1]", "z_ref[2]"),
             "res": tuple(f"residual[{i}]" for i in range(1, 5)), "norm": "residual.norm",
             "r_aux": ("r_aux[1]", "r_aux[2]"), "alarm": "alarm", "alarm_time": "alarm_time"}

    def setup(self):
        v = self.v
        self.m = AuxModel(from_values(AuxParams, v, "aux"), from_values(RobotParams, v, "robot"),
                          delay_tau=v["io.delay_tau_hat"], delay_vel=v["io.delay_vel_hat"])

    def compute(self, t):
        m, fv, S = self.m, self.fv, self.S
        s = m.s
        fv[S.z] = s[0:4]
        fv[S.z_hat] = s[8:12]
        fv[S.z_ref] = s[4:6]
        fv[S.res] = aux_residual(s)
        fv[S.norm] = m.residual_norm()
        fv[S.r_aux] = aux_tracking_error(s, m.p)
        fv[S.alarm] = m.alarm_time >= 0.0
        fv[S.alarm_time] = m.alarm_time

    compute_state = compute

    def advance(self, t, h):
        fv, S = self.fv, self.S
        self.m.step(t, h, fv[S.acc], fv[S.tau], fv[S.vh])

    def model_state(self):
        return self.m.get_state()

    def restore_model_state(self, s):
        self.m.set_state(s)
