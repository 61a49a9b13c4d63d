"""ODrive motor drivers on CAN (CANSimple through ODrive's DBC): the wheels of a robot plant
(:class:`ODriveWheels`), and a simulated pair that behaves like the firmware
(:class:`SimulatedODrivePair`)."""

from .cansimple import CanSimple, CanSimpleError
from .wheels import TRANSPORT, ODriveOptions, ODriveWheels

__all__ = ["TRANSPORT", "CanSimple", "CanSimpleError", "ODriveOptions", "ODriveWheels", "SimulatedODrivePair"]


def __getattr__(name):  # the simulated pair on first use: `python -m bridges.odrive.sim` runs it unimported
    if name == "SimulatedODrivePair":
        from .sim import SimulatedODrivePair
        return SimulatedODrivePair
    raise AttributeError(name)
