"""The PX4-like MAVLink test vehicle: the 6-DOF simulator behind PX4's wire behaviour."""

from rtdpd.sim.vehicle.link import (
    LinkFaults,
    SerialEndpoint,
    SerialLink,
    UdpLink,
    VehicleLinkError,
    VirtualPort,
    parse_serial_address,
    parse_udp_address,
)
from rtdpd.sim.vehicle.px4 import BatteryWarning, Mode
from rtdpd.sim.vehicle.vehicle import GripperCommand, ModeChange, ReceivedSetpoint, TestVehicle, VehicleFaults

__all__ = [
    "BatteryWarning",
    "GripperCommand",
    "LinkFaults",
    "Mode",
    "ModeChange",
    "ReceivedSetpoint",
    "SerialEndpoint",
    "SerialLink",
    "TestVehicle",
    "UdpLink",
    "VehicleFaults",
    "VehicleLinkError",
    "VirtualPort",
    "parse_serial_address",
    "parse_udp_address",
]
