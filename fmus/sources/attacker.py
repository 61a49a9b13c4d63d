"""Attacker FMU on one robot's actuator channel (controller -> plant) and sensor channel
(plant -> controller): off, FDI (Paper I eq. 17) or covert (Paper II eqs. 8-14).

It is the robot's channels, so the channels' own imperfections are here too (zero by
default): measurement noise on what the controller receives and a disturbance on the torque
the plant receives (formation_law.noise, seeded; the step counter is part of the FMU state).
Under a covert attack the virtual readings carry the same noise: the attacker imitates the
sensors, else the missing noise would give it away."""

from fmus import names
from fmus.slave import In, LawSlave, Out, P
from fmus.sources.common import PORTABLE, from_values, portable_params, robot_params
from formation_law.attack import Attacker as AttackModel
from formation_law.attack import actuator_attack, sensor_attack_active
from formation_law.noise import ACTUATORS, SENSORS, ChannelNoise
from formation_law.params import AttackParams, RobotParams

TAU_IN, SENS, LP = names.TAU_IN, names.SENSOR_CHANNELS, names.LEADER_POSE
S_IN, S_OUT = names.SENSOR_IN, names.SENSOR_OUT
_U = {"x": "m", "y": "m", "theta": "rad", "v": "m/s", "w": "rad/s", "L": "m", "psi": "rad"}
FOREVER = 1e9
_ATT_DOC = {
    "onset": ("s", "actuator attack start"), "duration": ("s", "actuator attack duration (1e9: for ever)"),
    "offset_v": ("N", "w_v = offset_v + amp_v sin(freq_v t + phase_v)"), "offset_w": ("N.m", "w_w offset"),
    "amp_v": ("N", "w_v amplitude"), "amp_w": ("N.m", "w_w amplitude"),
    "freq_v": ("rad/s", "w_v angular frequency"), "freq_w": ("rad/s", "w_w angular frequency"),
    "phase_v": ("rad", "w_v phase"), "phase_w": ("rad", "w_w phase"),
    "sensor_onset": ("s", "covert: sensors replaced by the virtual robot from this time"),
    "sensor_duration": ("s", "covert: sensor attack duration (1e9: for ever)"),
}


class Attacker(LawSlave):
    SPLIT, COMPUTE_BEFORE_ADVANCE = True, False
    DESCRIPTION = "Actuator FDI / covert attacker on one robot's actuator and sensor channels"
    VARS = [
        *robot_params(),
        *portable_params(),
        P("leader.d", 0.4, "m", "the leader's axle-to-controlled-point distance (virtual L, Psi)"),
        P("attack.mode", 0, "", "0 off, 1 actuator FDI, 2 covert (actuator + virtual sensors)"),
        *(P(f"attack.{k}", FOREVER if "duration" in k else 90.0 if "onset" in k else 0.0, u, d)
          for k, (u, d) in _ATT_DOC.items()),
        P("noise.seed", 0, "", "seed of the channel noise"),
        P("noise.stream", 0, "", "noise stream (robots under one seed draw different noise)"),
        *(P(f"noise.{n}", 0.0, _U[n], f"standard deviation of the measurement noise on {n}") for n in SENSORS),
        P("noise.tau_v", 0.0, "N", "standard deviation of the disturbance on the force the plant receives"),
        P("noise.tau_w", 0.0, "N.m", "standard deviation of the disturbance on the torque the plant receives"),
        In("tau_in.tau_v", 0.0, "N", "commanded force from the controller"),
        In("tau_in.tau_w", 0.0, "N.m", "commanded torque from the controller"),
        *(In(f"sensor_in.{n}", 0.0, _U[n], f"true {n} from the plant") for n in SENS),
        *(In(n, 0.0, u, "leader pose (followers: virtual L, Psi)") for n, u in zip(LP, ("m", "m", "rad"))),
        Out("tau_out.tau_v", 0.0, "N", "force to the plant", depends=TAU_IN),
        Out("tau_out.tau_w", 0.0, "N.m", "torque to the plant", depends=TAU_IN),
        *(Out(f"sensor_out.{n}", 0.0, _U[n], f"{n} reported to the controller", depends=S_IN + LP) for n in SENS),
        Out("attack.w_v", 0.0, "N", "injected force"),
        Out("attack.w_w", 0.0, "N.m", "injected torque"),
        Out("attack.sensor_active", False, "", "sensors replaced by the virtual robot", type="Boolean"),
    ]
    # the torque channel and the sensor channel are evaluated each when its inputs are final
    PARTS = {"torque": ("compute_torque", TAU_IN, names.TAU_OUT), "sensors": ("compute_sensors", S_IN + LP, S_OUT)}
    SLOTS = {"tau_in": TAU_IN, "s_in": S_IN, "lp": LP, "tau_out": names.TAU_OUT, "s_out": S_OUT,
             "w": ("attack.w_v", "attack.w_w"), "active": "attack.sensor_active"}

    def setup(self):
        v = self.v
        self.m = AttackModel(from_values(AttackParams, v, "attack"), from_values(RobotParams, v, "robot"),
                             RobotParams(d=v["leader.d"]), held=bool(v[PORTABLE]))
        self.noise = ChannelNoise(v["noise.seed"], v["noise.stream"], [v[f"noise.{n}"] for n in SENSORS],
                                  [v[f"noise.{n}"] for n in ACTUATORS])
        self.k = 0  # steps taken: the noise's whole state

    def compute(self, t):
        self.compute_torque(t)
        self.compute_sensors(t)
        self.compute_state(t)

    def compute_torque(self, t):
        fv, S = self.fv, self.S
        fv[S.tau_out] = self.noise.actuators(self.k, self.m.torque(t, fv[S.tau_in]))

    def compute_sensors(self, t):
        fv, S = self.fv, self.S
        fv[S.s_out] = self.noise.sensors(self.k, self.m.sensors(t, fv[S.s_in], fv[S.lp]))

    def compute_state(self, t):
        m, fv, S = self.m, self.fv, self.S
        fv[S.w] = actuator_attack(t, m.p)
        fv[S.active] = sensor_attack_active(t, m.p)

    def advance(self, t, h):
        fv, S = self.fv, self.S
        self.m.step(t, h, fv[S.tau_in], fv[S.s_in], fv[S.lp])
        self.k += 1

    def model_state(self):
        return {**self.m.get_state(), "noise_k": self.k}

    def restore_model_state(self, s):
        self.m.set_state(s)
        self.k = int(s["noise_k"])
