"""What the test vehicle records and what a test may switch on: mode changes, gripper commands,
received set-points, the vehicle's own faults and its offboard state."""

from __future__ import annotations

import math
from dataclasses import dataclass

from rtdpd.sim.vehicle.px4 import Mode


@dataclass(frozen=True)
class ModeChange:
    """One entry of :attr:`TestVehicle.mode_log`: when (monotonic wall time and simulated time), to what, why."""

    wall_s: float
    sim_s: float
    mode: Mode
    reason: str


@dataclass(frozen=True)
class GripperCommand:
    """One accepted MAV_CMD_DO_GRIPPER (monotonic wall time, sim time, instance 0..6, grab or release)."""

    wall_s: float
    sim_s: float
    instance: int
    grab: bool


@dataclass(frozen=True)
class ReceivedSetpoint:
    """One SET_POSITION_TARGET_LOCAL_NED as it arrived (monotonic wall time, sim time)."""

    wall_s: float
    sim_s: float
    type_mask: int
    position_ned_m: tuple[float, float, float]
    velocity_ned_mps: tuple[float, float, float]
    yaw_rad: float


@dataclass
class VehicleFaults:
    """Switchable faults of the vehicle itself (link faults live on :attr:`TestVehicle.link`)."""

    freeze_position: bool = False
    corrupt_position: str | None = None  # "nan" or "jump"
    jump_m: float = 500.0  # how far north "jump" moves the reported position
    refuse_offboard: bool = False
    deny_arming: bool = False
    ignore_setpoints: bool = False
    battery_drain_per_s: float = 0.0  # extra state of charge lost per simulated second (0..1)
    # The position estimate's faults (rtdpd.sim.vehicle.estimator; PX4 flies the estimate):
    position_drift_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)  # reported position walks (NED)
    position_step_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # ... or steps by this ...
    position_step_every_s: float = 0.0  # ... this often (simulated s)
    estimator_flags: int | None = None  # ESTIMATOR_STATUS flags instead of a healthy EKF2's
    max_thrust_fraction: float = 1.0  # each rotor gives at most this share of its full thrust (a sagging pack)
    wind_bias_ne_mps: tuple[float, float] = (0.0, 0.0)  # added to WIND_COV (EKF2 drag fusion mis-tuned)


@dataclass
class OffboardState:
    """The newest offboard set-point and when it came (simulated time), and whether PX4 is in its
    offboard-loss fallback, intending to return to OFFBOARD when set-points resume."""

    last_setpoint_sim: float = -math.inf
    setpoint: ReceivedSetpoint | None = None
    lost: bool = False
