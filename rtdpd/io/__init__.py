"""Adapters to the outside world: the vehicle link (``link``), the gripper and power-sensor
backends (``gripper``, ``power``, their shared ``device`` health), the flight log
(``flightlog``) and systemd's notify socket (``notify``).

The names below are the interface the daemon uses; backends are picked by configuration.
"""

from rtdpd.errors import DeviceError, FlightLogError, GripperError, PowerSensorError
from rtdpd.io.device import Device, DeviceHealth
from rtdpd.io.flightlog import FlightLog, new_log_name
from rtdpd.io.flightlog_read import read_flight_log
from rtdpd.io.gripper import Gripper, GripperResult, GripperState, VirtualGripper, open_gripper
from rtdpd.io.power import PowerSample, PowerSensor, VirtualPower, open_power

__all__ = [
    "Device",
    "DeviceError",
    "DeviceHealth",
    "FlightLog",
    "FlightLogError",
    "Gripper",
    "GripperError",
    "GripperResult",
    "GripperState",
    "PowerSample",
    "PowerSensor",
    "PowerSensorError",
    "VirtualGripper",
    "VirtualPower",
    "new_log_name",
    "open_gripper",
    "open_power",
    "read_flight_log",
]
