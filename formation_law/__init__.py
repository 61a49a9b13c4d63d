"""The control system of "Attack detection and mitigation in mobile robot formations".

Pure math (numpy and the standard library only): no FMI, no transport, no clock, no I/O.
The FMUs in :mod:`fmus`, the tests and the tools all call these functions; a law is written
once.
"""

from . import attack, aux, cart, control, params, robot

__all__ = ["attack", "aux", "cart", "control", "params", "robot"]
