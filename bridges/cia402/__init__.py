"""CiA 402 (CANopen) wheel drives: the driver (:class:`CiA402Wheels`) and a simulated pair on
``canopen``'s LocalNode (:class:`SimulatedCiA402Pair`), both from the shipped EDS."""

from .drive import TRANSPORT, CiA402Options, CiA402Wheels

__all__ = ["TRANSPORT", "CiA402Options", "CiA402Wheels", "SimulatedCiA402Pair"]


def __getattr__(name):  # the simulated pair on first use: `python -m bridges.cia402.sim` runs it unimported
    if name == "SimulatedCiA402Pair":
        from .sim import SimulatedCiA402Pair
        return SimulatedCiA402Pair
    raise AttributeError(name)
