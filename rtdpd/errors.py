"""Every exception rtdpd raises on purpose: one tree, each message a pilot can act on.

::

    RtdpdError
    ├── InvalidArgument      a value passed to a function is outside its domain (also a ValueError)
    ├── ConfigError          a configuration value or file; ``path`` names the key (also a ValueError)
    ├── UsageError           a command-line flag
    │   └── FileRefused      a file named by the user cannot be read or written; names it and why
    ├── PhysicsError         a physics routine got input outside its domain (also a ValueError)
    ├── PlanInfeasible       no velocity profile satisfies the airframe's limits
    ├── SimulationError      the closed-loop simulation did not arrive
    ├── PlotError            matplotlib is missing or a figure cannot be written
    ├── MissionRefused       a control request the daemon cannot carry out now
    ├── RequestError         a malformed control-socket request; the message names the field
    ├── ControlError         the CLI cannot reach the daemon
    ├── DaemonRefused        the daemon answered a CLI request with a refusal (its reason)
    ├── DaemonConflict       another live daemon owns the control socket or the autopilot link
    ├── LinkError            the autopilot cannot be reached, is not ready, or did not answer
    │   ├── LinkTimeout      a call that waits on the vehicle ran out of time (also a TimeoutError)
    │   ├── CommandFailed    the vehicle answered a command with a failure; ``result`` names it
    │   └── UnsafeVehicleConfig  PX4 parameters that would keep a lost vehicle flying
    ├── DeviceError          a hardware backend beside the autopilot
    │   ├── GripperError     the gripper did not do what it was told
    │   └── PowerSensorError a power reading could not be understood or the sensor failed
    ├── FlightLogError       the flight log cannot be written or read
    ├── CalibrationError     flight logs that cannot calibrate the airframe; names the file and what is missing
    └── VehicleLinkError     the test vehicle cannot open or use its endpoint

Code outside this module raises only these (``InvalidArgument`` where a plain
``ValueError`` would otherwise be raised), so a caller can catch ``RtdpdError`` and know it
holds a message written for a person.
"""

from __future__ import annotations


class RtdpdError(Exception):
    """Base of every error rtdpd raises on purpose."""


class InvalidArgument(RtdpdError, ValueError):
    """A value passed to a function is outside its domain; the message names it."""


class ConfigError(RtdpdError, ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range, or the
    file itself cannot be read.

    ``path`` is the dotted key path (``planner.horizon_stages``), a line (``line 3``) or
    ``(file)``, so the message can point at what to fix.
    """

    def __init__(self, path: str, problem: str, source: str | None = None) -> None:
        self.path = path
        self.problem = problem
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{path}: {problem}")


class UsageError(RtdpdError):
    """A command-line flag has a value the command cannot use."""


class FileRefused(UsageError):
    """A file the user named cannot be used: not a regular file, too large, a line too long,
    not UTF-8, or an output whose format or place cannot be written. ``path`` is the file
    (or the flag and its value), ``where`` a line (``line 3``) or ``(file)``."""

    def __init__(self, path: object, where: str, problem: str) -> None:
        self.path = str(path)
        self.where = where
        self.problem = problem
        super().__init__(f"{path}: {problem}" if where == "(file)" else f"{path}: {where}: {problem}")


class PhysicsError(RtdpdError, ValueError):
    """A physics routine got input outside its domain or did not converge."""


class PlanInfeasible(RtdpdError):
    """No velocity profile satisfies the airframe's limits for the requested sweep."""


class SimulationError(RtdpdError):
    """A closed-loop simulation did not reach B within ``sim.timeout_s``."""


class PlotError(RtdpdError):
    """A figure cannot be drawn (matplotlib missing) or written."""


class MissionRefused(RtdpdError):
    """A control request the daemon cannot carry out now; the message says why."""


class RequestError(RtdpdError):
    """A control request that is malformed; the message names the field."""


class ControlError(RtdpdError):
    """The CLI cannot reach the daemon; the message says where it looked."""


class DaemonRefused(RtdpdError):
    """The daemon refused a request of the CLI; the message is the daemon's reason (what to fix)."""


class DaemonConflict(RtdpdError):
    """Another live ``rtdpd serve`` owns the control socket or the autopilot link."""


class LinkError(RtdpdError):
    """The autopilot cannot be reached or is not ready; the message says which check failed."""


class LinkTimeout(LinkError, TimeoutError):
    """A call that waits on the vehicle did not complete in time; the message names it."""


class CommandFailed(LinkError):
    """The vehicle answered a command with a failure result (MAVSDK's result name, e.g.
    ``COMMAND_DENIED``); the link policy decides whether it is final or worth a retry."""

    def __init__(self, what: str, result: str) -> None:
        self.what = what
        self.result = result
        super().__init__(f"{what}: {result}")


class UnsafeVehicleConfig(LinkError):
    """PX4 parameters that make an unattended transport unsafe; the message says what to set."""


class DeviceError(RtdpdError):
    """A hardware backend beside the autopilot (gripper, power sensor) failed."""


class GripperError(DeviceError):
    """The gripper did not do what it was told; the message says what to check."""


class PowerSensorError(DeviceError):
    """A power reading could not be understood (the message quotes the line) or the sensor failed."""


class FlightLogError(RtdpdError):
    """The flight log cannot be written or read; the path and the reason say what to fix."""


class CalibrationError(RtdpdError):
    """Flight logs cannot calibrate the airframe (no current, too short, too little speed); the
    message names the file and what is missing."""


class VehicleLinkError(RtdpdError):
    """The test vehicle cannot open or use its endpoint."""
