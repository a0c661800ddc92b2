"""The PX4-like MAVLink test vehicle: the 6-DOF simulator behind PX4's wire behaviour."""

from rtdpd.sim.vehicle.link import LinkFaults, VehicleLinkError, parse_udp_address
from rtdpd.sim.vehicle.px4 import Mode
from rtdpd.sim.vehicle.vehicle import ReceivedSetpoint, TestVehicle, VehicleFaults

__all__ = [
    "LinkFaults",
    "Mode",
    "ReceivedSetpoint",
    "TestVehicle",
    "VehicleFaults",
    "VehicleLinkError",
    "parse_udp_address",
]
