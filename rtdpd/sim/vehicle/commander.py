"""PX4's commander on the test vehicle: navigation states, arming and disarming, and the failsafes
(offboard loss, battery) with PX4 v1.15's rules (commander/failsafe/failsafe.cpp, framework.cpp).

- offboard: loss after COM_OF_LOSS_T switches to COM_OBL_RC_ACT (Position/Altitude/Manual hold
  position here, as PX4 without RC ends up doing; Return, Land, Hold, Terminate, Disarm); set-points
  that resume after such a loss put the vehicle back in OFFBOARD by itself, never after a user's mode
  change (a command, or a ground station's DO_SET_MODE) nor during a battery failsafe; OFFBOARD and
  arming are refused without a set-point within COM_OF_LOSS_T;
- battery: warnings below BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR as STATUSTEXT (PX4 sends them as
  events); while armed and in the air, COM_LOW_BAT_ACT's action at critical/emergency (2 Land; 3 Return
  then Land; 1 Return), first COM_FAIL_ACT_T in Hold unless already in a failsafe, none for a level
  already present at arming; the action stays (set-points do not bring OFFBOARD back) until a user's
  mode change takes over, which a worse level overrides again;
- disarm: COM_DISARM_LAND after touchdown in Land (the navigator's), on command, on termination; once
  disarmed PX4 shows the last mode a user chose that does not prevent arming.

Not modelled: RC and data-link loss (no RC; the GCS link's loss triggers nothing), geofence,
COM_DISARM_PRFLT, the battery's remaining-flight-time failsafe.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from rtdpd import clock
from rtdpd.sim.vehicle import px4
from rtdpd.sim.vehicle.battery import BATTERY_WARNING_TEXT, BatteryFailsafe, warning_level
from rtdpd.sim.vehicle.link import mavlink
from rtdpd.sim.vehicle.px4 import BatteryWarning, Mode
from rtdpd.sim.vehicle.records import ModeChange, ReceivedSetpoint

if TYPE_CHECKING:
    from rtdpd.sim.vehicle.vehicle import TestVehicle

FORCE_ARM_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2 that skips the checks


class Commander:
    """Navigation state, arming and failsafes of one vehicle (its state lives on the vehicle)."""

    def __init__(self, vehicle: TestVehicle) -> None:
        self.v = vehicle
        self.battery_fs = BatteryFailsafe()

    # ------------------------------------------------------------------ modes

    def set_mode(self, mode: Mode, reason: str, *, user: bool = False) -> None:
        """Switch the navigation state; ``user`` marks a user's intent (a command), which ends both the wish
        to return to OFFBOARD after an offboard loss and a battery failsafe's hold on the vehicle."""
        v = self.v
        if user:
            v._offboard.lost = False
            self.battery_fs.stand_down()
            if mode not in px4.PREVENTS_ARMING:
                v.mode_after_disarm = mode
        if mode is v.mode:
            return
        n, e, d = v.estimator.reported(v._hex.ned_position())
        if mode in (Mode.HOLD, Mode.POSCTL, Mode.ALTCTL, Mode.STABILIZED, Mode.LAND):
            v._target_ned = (n, e, d)
        v.mode = mode
        v.mode_log.append(ModeChange(clock.now(), v.sim_s, mode, reason))
        v.streams.status(f"mode {mode.name}: {reason}")

    def mode_request(self, mode: Mode) -> int:
        """A user's request for ``mode`` (DO_SET_MODE, Return); PX4's MAV_RESULT."""
        v = self.v
        if mode is Mode.OFFBOARD and v.armed:
            fresh = v.sim_s - v._offboard.last_setpoint_sim <= float(v.params["COM_OF_LOSS_T"].value)
            if v.faults.refuse_offboard or not fresh or not v.healthy:
                v.streams.status("Switching to Offboard is currently not available", severity=4)
                return px4.TEMPORARILY_REJECTED
        if mode is Mode.OFFBOARD and v.faults.refuse_offboard:
            return px4.TEMPORARILY_REJECTED
        self.set_mode(mode, "commanded", user=True)
        return px4.ACCEPTED

    def no_offboard_signal(self) -> bool:
        """In OFFBOARD without a set-point for COM_OF_LOSS_T (PX4 then refuses to arm)."""
        v = self.v
        loss_t = float(v.params["COM_OF_LOSS_T"].value)
        return v.mode is Mode.OFFBOARD and v.sim_s - v._offboard.last_setpoint_sim > loss_t

    # ------------------------------------------------------------------ arming

    def arm_command(self, want: float, force: bool) -> int | None:
        """MAV_CMD_COMPONENT_ARM_DISARM: PX4's result, None where PX4 does not answer."""
        v = self.v
        if want not in (0.0, 1.0):
            return None
        if want == 0.0:
            if v.armed and not v.landed and not force:
                return px4.TEMPORARILY_REJECTED
            self.disarm("commanded")
            return px4.ACCEPTED
        if v.armed:
            return px4.ACCEPTED
        if not force:
            if v.faults.deny_arming or not v.healthy:
                v.streams.status("Arming denied: Resolve system health failures first", severity=3)
                return px4.TEMPORARILY_REJECTED
            if self.no_offboard_signal():
                v.streams.status("Arming denied: No offboard signal", severity=3)
                return px4.TEMPORARILY_REJECTED
        v.armed = True
        level = warning_level(v._battery, v.params)  # PX4 acts only on a battery level worse than the one at arming
        self.battery_fs = BatteryFailsafe(handled=level)
        v._target_ned = v.estimator.reported(v._hex.ned_position())
        v.streams.status("Armed by external command")
        return px4.ACCEPTED

    def disarm(self, reason: str) -> None:
        v = self.v
        if v.armed:
            v.armed = False
            self.battery_fs.stand_down()
            v.streams.status(f"Disarmed: {reason}")
            if v.mode is not Mode.TERMINATION:
                self.set_mode(v.mode_after_disarm, f"disarmed ({reason})")

    # ------------------------------------------------------------------ offboard

    def on_setpoint(self, msg: Any, now: float) -> None:
        """A SET_POSITION_TARGET_LOCAL_NED: the newest set-point, and OFFBOARD back after a loss."""
        v = self.v
        if v.faults.ignore_setpoints or msg.target_system not in (0, v.system_id):
            return
        if msg.coordinate_frame not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_NED):
            return
        sp = ReceivedSetpoint(now, v.sim_s, msg.type_mask, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz), msg.yaw)
        v.setpoints.append(sp)
        off = v._offboard
        off.last_setpoint_sim = v.sim_s
        off.setpoint = sp
        # Only the offboard-loss fallback ends when set-points resume; a battery failsafe stays.
        if off.lost and v.armed and v.mode is not Mode.OFFBOARD and not self.battery_fs.in_charge:
            self.set_mode(Mode.OFFBOARD, "offboard setpoints resumed")
            off.lost = False

    def offboard_lost(self) -> None:
        v = self.v
        action = int(v.params["COM_OBL_RC_ACT"].value)
        v.streams.status("Failsafe activated: no offboard", severity=4)
        v._offboard.lost = True
        if action == 7:
            self.disarm("offboard loss: disarm")
            return
        self.set_mode(px4.OFFBOARD_LOSS_ACTION.get(action, Mode.POSCTL), f"offboard loss, COM_OBL_RC_ACT={action}")

    # ------------------------------------------------------------------ every control period

    def check_failsafes(self) -> None:
        """While armed, each control period: the battery failsafe, then offboard loss."""
        v = self.v
        self.battery_failsafe()
        since_setpoint = v.sim_s - v._offboard.last_setpoint_sim
        if v.mode is Mode.OFFBOARD and since_setpoint > float(v.params["COM_OF_LOSS_T"].value):
            self.offboard_lost()

    def battery_failsafe(self) -> None:
        """PX4's battery failsafe, while armed: a warning at each new level; at critical and emergency the
        COM_LOW_BAT_ACT action, once in the air, after COM_FAIL_ACT_T in Hold unless already in a failsafe.

        As PX4's framework: no action for a level already present at arming; the action lasts (the charge
        does not come back), so set-points that continue never return the vehicle to OFFBOARD; a user's mode
        change takes over until a worse level; no new Return while already returning or landing.
        """
        v, fs, p = self.v, self.battery_fs, self.v.params
        if fs.delayed is not None and v.sim_s >= fs.hold_until_s:
            mode, fs.delayed, fs.hold_until_s = fs.delayed, None, math.inf
            fs.action = mode
            v.streams.status("Failsafe activated", severity=mavlink.MAV_SEVERITY_CRITICAL)
            self.set_mode(mode, f"battery failsafe, Hold of COM_FAIL_ACT_T over: {mode.name}")
        level = max(warning_level(v._battery, p), fs.warned)
        act = int(p["COM_LOW_BAT_ACT"].value)
        wanted = px4.battery_failsafe_mode(act, level)
        acts = wanted is not None and level > fs.handled and not v.landed
        if level > fs.warned:  # PX4 sends these as events; STATUSTEXT here, as there is no events protocol
            self._warn(level, wanted if acts else None)
        if not acts or wanted is None:
            return
        fs.handled = level
        self._battery_action(wanted, f"battery {level.name.lower()}, COM_LOW_BAT_ACT={act}")

    def _warn(self, level: BatteryWarning, action: Mode | None) -> None:
        self.battery_fs.warned = level
        severity, advice = BATTERY_WARNING_TEXT[level]
        if action is not None:
            self.v.streams.status(f"{level.text}: switching to {px4.FAILSAFE_ACTION_NAME[action]}", severity)
        else:
            self.v.streams.status(f"{level.text}, {advice}", severity)

    def _battery_action(self, wanted: Mode, reason: str) -> None:
        """COM_LOW_BAT_ACT's ``wanted`` mode: after the COM_FAIL_ACT_T Hold, or at once when in a failsafe."""
        v, fs = self.v, self.battery_fs
        if fs.delayed is not None:  # a worse level during the Hold: its action follows when the Hold ends
            fs.delayed = wanted
            return
        if wanted is Mode.RTL and v.mode in (Mode.RTL, Mode.LAND):
            fs.action = v.mode  # PX4 restarts no Return and turns no landing into one
            return
        delay = float(v.params["COM_FAIL_ACT_T"].value)
        in_failsafe = fs.action is not None or (v._offboard.lost and v.mode in (Mode.RTL, Mode.LAND))
        if delay > 0.1 and not in_failsafe:
            fs.delayed, fs.hold_until_s = wanted, v.sim_s + delay
            v.streams.status(
                f"Failsafe activated: entering Hold for {round(delay)} seconds", mavlink.MAV_SEVERITY_CRITICAL
            )
            self.set_mode(Mode.HOLD, f"{reason}: Hold {delay:g} s, then {wanted.name}")
            return
        fs.action = wanted
        v.streams.status("Failsafe activated", severity=mavlink.MAV_SEVERITY_CRITICAL)
        self.set_mode(wanted, reason)
