"""CiA 402 (CANopen) wheel drives: the driver (:class:`CiA402Wheels`) and a simulated pair on
``canopen``'s LocalNode (:class:`SimulatedCiA402Pair`), both from the shipped EDS."""

from .drive import TRANSPORT, CiA402Options, CiA402Wheels
from .sim import SimulatedCiA402Pair

__all__ = ["TRANSPORT", "CiA402Options", "CiA402Wheels", "SimulatedCiA402Pair"]
