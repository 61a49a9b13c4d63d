"""Reference cart FMU: Paper I eq. (2), exact unicycle solution, piecewise-constant profile."""

from fmus.slave import LawSlave, Out, P
from fmus.sources.common import portable_params
from formation_law.cart import cart_step, cart_velocity
from formation_law.params import CartProfile

POSE = ("pose.x", "pose.y", "pose.theta")


def parse_profile(text: str) -> tuple:
    """'t0:t1:w, ...' -> ((t0, t1, w), ...); empty -> no turn."""
    segs = []
    for part in filter(None, (s.strip() for s in text.split(","))):
        bits = part.split(":")
        if len(bits) != 3:
            raise ValueError(f"cart.w_profile: segment {part!r} is not 't_start:t_end:w'")
        t0, t1, w = (float(b) for b in bits)
        if t1 < t0:
            raise ValueError(f"cart.w_profile: segment {part!r} ends before it starts")
        segs.append((t0, t1, w))
    return tuple(segs)


class ReferenceCart(LawSlave):
    SPLIT, COMPUTE_BEFORE_ADVANCE = True, False  # every output depends on the state only
    DESCRIPTION = "Reference cart (Paper I eq. 2) with a piecewise-constant v_r, w_r profile"
    VARS = [
        *portable_params(),  # no output depends on an input: nothing to hold
        P("cart.v_r", 0.8, "m/s", "linear velocity v_r"),
        P("cart.w_profile", "10:25:0.15,40:55:-0.15", "",
          "angular velocity profile 't_start:t_end:w_r, ...' [s:s:rad/s], 0 elsewhere"),
        P("init.x", 0.0, "m", "initial X"),
        P("init.y", 0.0, "m", "initial Y"),
        P("init.theta", 0.0, "rad", "initial heading"),
        Out("pose.x", 0.0, "m", "X_r"),
        Out("pose.y", 0.0, "m", "Y_r"),
        Out("pose.theta", 0.0, "rad", "theta_r"),
        Out("vel.v", 0.0, "m/s", "v_r"),
        Out("vel.w", 0.0, "rad/s", "w_r"),
        Out("acc.v_dot", 0.0, "m/s2", "dv_r/dt (0 between switches)"),
        Out("acc.w_dot", 0.0, "rad/s2", "dw_r/dt (0 between switches)"),
    ]

    SLOTS = {"pose": POSE, "vel": ("vel.v", "vel.w")}

    def setup(self):
        v = self.v
        self.p = CartProfile(v_r=v["cart.v_r"], w_segments=parse_profile(v["cart.w_profile"]))
        self.s = tuple(v[f"init.{n}"] for n in ("x", "y", "theta"))

    def compute(self, t):
        fv, S = self.fv, self.S
        fv[S.pose] = self.s
        fv[S.vel] = cart_velocity(t, self.p)

    compute_state = compute

    def advance(self, t, h):
        self.s = cart_step(self.s, t, h, self.p)

    def model_state(self):
        return list(self.s)

    def restore_model_state(self, s):
        self.s = tuple(s)
