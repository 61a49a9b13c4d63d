"""Variable tables shared by several FMUs (defined once; bundled into each FMU)."""

from __future__ import annotations

import math
from dataclasses import fields

from fmus.slave import P
from formation_law.params import ControlGains, RobotParams

_ROBOT_DOC = {
    "m": ("kg", "robot mass"),
    "I": ("kg.m2", "robot moment of inertia"),
    "R": ("m", "half axle: wheel to centre"),
    "r": ("m", "wheel radius"),
    "d": ("m", "axle centre to the controlled point ahead of it"),
    "mu1": ("N", "linear static (sign) friction coefficient"),
    "mu2": ("N.s/m", "linear viscous friction coefficient"),
    "mu3": ("N.m", "angular static (sign) friction coefficient"),
    "mu4": ("N.m.s/rad", "angular viscous friction coefficient"),
    "sign_eps": ("m/s", "width of the smooth sign tanh(x/eps) in the friction"),
    "exact_sign": ("", "use the exact sign in the friction instead of tanh(x/eps)"),
}

_GAIN_DOC = {
    "k1": ("1/s", "backstepping gain k1"), "k2": ("1/s", "backstepping gain k2"),
    "k3": ("1/s", "backstepping gain k3"), "k4": ("1/s", "velocity loop gain k4"),
    "l1": ("1/s", "observer gain l1"), "l2": ("1/s", "observer gain l2"), "l3": ("1/s", "observer gain l3"),
    "l4": ("1/s", "observer gain l4"), "l5": ("1/s", "observer gain l5"),
}


def dataclass_params(cls, prefix, docs):
    d = cls()
    return [P(f"{prefix}.{f.name}", getattr(d, f.name), *docs[f.name]) for f in fields(cls)]


def robot_params():
    return dataclass_params(RobotParams, "robot", _ROBOT_DOC)


def gain_params():
    return dataclass_params(ControlGains, "gain", _GAIN_DOC)


def finite(x: float, what: str) -> float:
    """x if finite, else a ValueError naming the quantity (divergence is reported, not hidden)."""
    if not math.isfinite(x):
        raise ValueError(f"{what} is not finite ({x}): the formation diverged")
    return x


def from_values(cls, v: dict, prefix: str, **overrides):
    """Instance of the params dataclass ``cls`` from FMU values named ``prefix.<field>``."""
    kw = {}
    for f in fields(cls):
        key = f"{prefix}.{f.name}"
        if key in v:
            kw[f.name] = v[key]
    kw.update(overrides)
    return cls(**kw)


PORTABLE = "io.portable"
PORTABLE_DOC = ("portable mode: every output that depends on inputs holds, from t_k+1 to the next "
                "step, what the model computed at t_k (a one-sample computational delay), so no "
                "output depends on an input and masters that do not resolve feedthrough agree")


def portable_params(*delays):
    """The portable-mode switch and the known delays (Integer steps) of a model: (name, doc)."""
    return [P(PORTABLE, False, "", PORTABLE_DOC), *(P(n, 0, "", d) for n, d in delays)]
