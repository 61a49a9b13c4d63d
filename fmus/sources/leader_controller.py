"""Leader controller-observer FMU (tracks the reference cart)."""

from fmus import names
from fmus.sources.controller import _Controller, _shared_vars
from formation_law.control import LEADER

Y, REF = names.Y_LEADER, names.CART_REF


class LeaderController(_Controller):
    DESCRIPTION = "Leader observer-based backstepping controller, residual detector, FLNN mitigation (Paper I)"
    ROLE, Y, REF = LEADER, Y, REF
    VARS = _shared_vars(Y, REF, ["X", "Y", "theta", "v", "w"])
