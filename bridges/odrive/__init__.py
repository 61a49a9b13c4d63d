"""ODrive motor drivers on CAN (CANSimple through ODrive's DBC): the wheels of a robot plant
(:class:`ODriveWheels`), and a simulated pair that behaves like the firmware
(:class:`SimulatedODrivePair`)."""

from .cansimple import CanSimple, CanSimpleError
from .sim import SimulatedODrivePair
from .wheels import TRANSPORT, ODriveOptions, ODriveWheels

__all__ = ["TRANSPORT", "CanSimple", "CanSimpleError", "ODriveOptions", "ODriveWheels", "SimulatedODrivePair"]
