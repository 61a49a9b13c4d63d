"""Leader controller-observer FMU (tracks the reference cart)."""

from fmus.sources.controller import _Controller, _shared_vars
from formation_law.control import LEADER

Y = ("y.x", "y.y", "y.theta", "y.v", "y.w")
REF = ("cart.x", "cart.y", "cart.theta", "cart.v", "cart.w", "cart.v_dot", "cart.w_dot")


class LeaderController(_Controller):
    DESCRIPTION = "Leader observer-based backstepping controller, residual detector, FLNN mitigation (Paper I)"
    ROLE, Y, REF = LEADER, Y, REF
    VARS = _shared_vars(Y, REF, ["X", "Y", "theta", "v", "w"])
