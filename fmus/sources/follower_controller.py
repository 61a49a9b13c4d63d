"""Follower controller-observer FMU (separation-bearing control to its leader)."""

from dataclasses import replace

from fmus import names
from fmus.slave import P
from fmus.sources.controller import _Controller, _shared_vars
from formation_law.control import FOLLOWER
from formation_law.params import FormationGeometry

Y, REF = names.Y_FOLLOWER, names.LEADER_REF
_G = FormationGeometry()
_START = {"init.x_hat[1]": _G.L_d, "init.x_hat[2]": _G.psi_d, "y.L": _G.L_d, "y.psi": _G.psi_d}


class FollowerController(_Controller):
    DESCRIPTION = ("Follower observer-based separation-bearing controller, residual detector, "
                   "FLNN mitigation (Paper I)")
    ROLE, Y, REF = FOLLOWER, Y, REF
    VARS = [
        P("geom.L_d", FormationGeometry().L_d, "m", "desired separation L_d"),
        P("geom.psi_d", FormationGeometry().psi_d, "rad", "desired bearing Psi_d"),
        *_shared_vars(Y, REF, ["L", "Psi", "theta", "v", "w"]),
    ]
    # a follower's observer (and input) start at the desired separation and bearing, not at L = 0
    VARS = [replace(v, start=_START[v.name]) if v.name in _START else v for v in VARS]
