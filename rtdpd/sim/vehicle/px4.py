"""What PX4 v1.15 looks like on the wire: modes, parameters, status bits.

Values read from PX4's source (commander/px4_custom_mode.h, mavlink streams, parameter
definitions, commander/failsafe/failsafe.cpp and framework.cpp, lib/battery) and from the behaviour
recorded in ``shared/notes/px4_and_mavsdk_facts.md``.
"""

from __future__ import annotations

import dataclasses
import enum
import struct
from dataclasses import dataclass

from rtdpd.config import Px4Config

# HEARTBEAT identity
MAV_AUTOPILOT_PX4 = 12
MAV_TYPE_QUADROTOR = 2
MAV_TYPE_HEXAROTOR = 13
MAV_TYPE_OCTOROTOR = 14
#: MAV_TYPE by rotor count, as PX4's airframes set it (rc.mc_defaults: 2; hexa and octo
#: airframes 13 and 14); PX4 sends the MAV_TYPE parameter in its HEARTBEAT.
MAV_TYPE_BY_ROTORS = {4: MAV_TYPE_QUADROTOR, 6: MAV_TYPE_HEXAROTOR, 8: MAV_TYPE_OCTOROTOR}
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (4 << 8) | 255  # v1.15.4, release
CAPABILITIES = 59647  # MISSION_FLOAT|PARAM_FLOAT|MISSION_INT|COMMAND_INT|PARAM_ENCODE_BYTEWISE|FTP|
#                       SET_ATTITUDE_TARGET|SET_POSITION_TARGET_LOCAL_NED|FLIGHT_TERMINATION|MAVLINK2|FENCE|RALLY

# base_mode flags
MODE_FLAG_CUSTOM = 1
MODE_FLAG_ARMED = 128

# system_status
STATE_UNINIT, STATE_STANDBY, STATE_ACTIVE, STATE_CRITICAL, STATE_TERMINATION = 0, 3, 4, 5, 7

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED, IN_PROGRESS = 0, 1, 2, 3, 4, 5

# SYS_STATUS sensor bits
SENSOR_GYRO, SENSOR_ACCEL, SENSOR_MAG, SENSOR_BARO, SENSOR_GPS = 1, 2, 4, 8, 32
SENSOR_RC, SENSOR_AHRS, SENSOR_BATTERY, PREARM_CHECK = 1 << 16, 1 << 21, 1 << 25, 1 << 28
SENSORS_PRESENT = SENSOR_GYRO | SENSOR_MAG | SENSOR_BARO | SENSOR_GPS | SENSOR_AHRS | SENSOR_BATTERY  # 0x0220002D
SENSORS_HEALTHY = SENSORS_PRESENT | SENSOR_ACCEL  # PX4 never marks the accelerometer present, only healthy

# EXTENDED_SYS_STATE landed_state
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4


class Mode(enum.Enum):
    """PX4 navigation states the test vehicle flies, as (main mode, sub mode)."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    TAKEOFF = (4, 2)
    HOLD = (4, 3)  # AUTO_LOITER
    MISSION = (4, 4)
    RTL = (4, 5)
    LAND = (4, 6)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)
    TERMINATION = (10, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (main << 16) | (sub << 24)

    @property
    def base_flags(self) -> int:
        """base_mode without the armed bit, as PX4 reports it for this state."""
        main: int = self.value[0]
        if main == 4:
            return 29  # custom | stabilize | guided | auto
        if self is Mode.OFFBOARD:
            return 17
        return 81  # manual-style: custom | stabilize | manual input

    @classmethod
    def from_command(cls, main: int, sub: int) -> Mode | None:
        for mode in cls:
            m, s = mode.value
            if m == main and (m != 4 or s == sub):
                return mode
        return None


#: Navigation states whose requirements prevent arming (commander's mode_requirements.cpp): a
#: user's switch to one of them does not change the mode PX4 returns to on disarming.
PREVENTS_ARMING = frozenset({Mode.RTL, Mode.LAND, Mode.TERMINATION})

#: COM_OBL_RC_ACT → the mode PX4 falls back to on offboard loss (7 = disarm is handled apart).
OFFBOARD_LOSS_ACTION = {
    0: Mode.POSCTL,
    1: Mode.ALTCTL,
    2: Mode.STABILIZED,
    3: Mode.RTL,
    4: Mode.LAND,
    5: Mode.HOLD,
    6: Mode.TERMINATION,
}


class BatteryWarning(enum.IntEnum):
    """battery_status.warning as PX4's battery library sets it (lib/battery: state of charge *below* a threshold)."""

    NONE = 0
    LOW = 1  # < BAT_LOW_THR
    CRITICAL = 2  # < BAT_CRIT_THR
    EMERGENCY = 3  # < BAT_EMERGEN_THR

    @property
    def text(self) -> str:
        """The cause as PX4's failsafe notification names it."""
        return {1: "Low battery level", 2: "Critical battery level", 3: "Emergency battery level"}.get(self, "")


def battery_warning(soc: float, low: float, critical: float, emergency: float) -> BatteryWarning:
    """Battery::determineWarning: the worst threshold the state of charge (0..1) is below."""
    if soc < emergency:
        return BatteryWarning.EMERGENCY
    if soc < critical:
        return BatteryWarning.CRITICAL
    if soc < low:
        return BatteryWarning.LOW
    return BatteryWarning.NONE


def battery_failsafe_mode(com_low_bat_act: int, warning: BatteryWarning) -> Mode | None:
    """Failsafe::fromBatteryWarningActParam: the mode COM_LOW_BAT_ACT asks for at this warning, None = warn only.

    COM_LOW_BAT_ACT: 0 Warning (default), 2 Land, 3 Return at critical and Land at emergency; 1 (Return at
    both) is no longer offered by the parameter's metadata but the failsafe code still handles it.
    """
    if warning is BatteryWarning.CRITICAL:
        return {1: Mode.RTL, 2: Mode.LAND, 3: Mode.RTL}.get(com_low_bat_act)
    if warning is BatteryWarning.EMERGENCY:
        return {1: Mode.RTL, 2: Mode.LAND, 3: Mode.LAND}.get(com_low_bat_act)
    return None


#: Failsafe action names in PX4's notifications (events failsafe_action_t).
FAILSAFE_ACTION_NAME = {Mode.HOLD: "Hold", Mode.RTL: "Return", Mode.LAND: "Land"}

PARAM_REAL32 = 9
PARAM_INT32 = 6


@dataclass
class Param:
    name: str
    type: int
    value: float | int

    def wire_value(self) -> float:
        """PARAM_VALUE's float field: INT32 bytes reinterpreted (PX4 encodes bytewise)."""
        if self.type == PARAM_INT32:
            return float(struct.unpack("<f", struct.pack("<i", int(self.value)))[0])
        return float(self.value)

    def set_from_wire(self, raw: float, raw_type: int) -> bool:
        """Apply a PARAM_SET; False when the type does not match (PX4 then stays silent)."""
        if raw_type != self.type:
            return False
        if self.type == PARAM_INT32:
            self.value = struct.unpack("<i", struct.pack("<f", raw))[0]
        else:
            self.value = float(raw)
        return True


def default_params(control: Px4Config | None = None) -> dict[str, Param]:
    """PX4 v1.15 defaults of every parameter the test vehicle uses or a client reads; the
    multicopter control ones (MPC_*, MC_*) as ``control`` sets them (PX4's defaults if None)."""
    floats = {
        "COM_OF_LOSS_T": 1.0,
        "COM_DISARM_LAND": 2.0,
        "COM_DISARM_PRFLT": 10.0,
        "COM_FAIL_ACT_T": 5.0,
        "MPC_ACC_HOR_MAX": 5.0,
        "MPC_JERK_AUTO": 4.0,
        "MPC_JERK_MAX": 8.0,
        "MPC_LAND_ALT1": 10.0,
        "MPC_LAND_ALT2": 5.0,
        "MIS_TAKEOFF_ALT": 2.5,
        "RTL_RETURN_ALT": 30.0,
        "PD_GRIPPER_TO": 1.0,
        "BAT_LOW_THR": 0.15,
        "BAT_CRIT_THR": 0.07,
        "BAT_EMERGEN_THR": 0.05,
    }
    ints = {
        "COM_OBL_RC_ACT": 0,
        "COM_LOW_BAT_ACT": 0,
        "COM_RCL_EXCEPT": 0,
        "COM_DL_LOSS_T": 10,
        "NAV_DLL_ACT": 0,
        "NAV_RCL_ACT": 2,
        "COM_RC_IN_MODE": 1,
        "PD_GRIPPER_EN": 1,
        "MAV_TYPE": MAV_TYPE_HEXAROTOR,
        "SYS_HITL": 0,
        "CAL_GYRO0_ID": 1310988,
        "CAL_ACC0_ID": 1310988,
        "CAL_MAG0_ID": 197388,
    }
    for f in dataclasses.fields(Px4Config):
        value = getattr(control or Px4Config(), f.name)
        (ints if f.type in (int, "int") else floats)[f.name] = value
    params = {k: Param(k, PARAM_REAL32, float(v)) for k, v in floats.items()}
    params.update({k: Param(k, PARAM_INT32, int(v)) for k, v in ints.items()})
    return dict(sorted(params.items()))
