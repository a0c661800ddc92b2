"""PX4 wire facts of the test vehicle, without a network."""

from __future__ import annotations

import struct

import pytest

from rtdpd.physics.geo import GeoReference
from rtdpd.sim.vehicle.px4 import (
    PARAM_INT32,
    PARAM_REAL32,
    BatteryWarning,
    Mode,
    Param,
    battery_failsafe_mode,
    battery_warning,
    default_params,
)


@pytest.mark.parametrize(
    ("mode", "custom"),
    [(Mode.OFFBOARD, 393216), (Mode.HOLD, 50593792), (Mode.TAKEOFF, 33816576), (Mode.LAND, 100925440),
     (Mode.POSCTL, 196608), (Mode.RTL, 84148224)],
)  # fmt: skip
def test_custom_modes_are_px4s(mode: Mode, custom: int) -> None:
    assert mode.custom_mode == custom
    assert Mode.from_command(*mode.value) is mode


def test_unsupported_auto_sub_mode_is_rejected() -> None:
    assert Mode.from_command(4, 1) is None  # AUTO_READY
    assert Mode.from_command(4, 7) is None


def test_int_params_are_bytewise_like_px4() -> None:
    p = Param("COM_OBL_RC_ACT", PARAM_INT32, 4)
    assert struct.pack("<f", p.wire_value()) == struct.pack("<i", 4)
    assert p.set_from_wire(struct.unpack("<f", struct.pack("<i", 7))[0], PARAM_INT32) and p.value == 7
    assert not p.set_from_wire(7.0, PARAM_REAL32) and p.value == 7  # wrong type: PX4 stays silent
    defaults = default_params()
    assert defaults["COM_OF_LOSS_T"].value == 1.0 and defaults["COM_OF_LOSS_T"].type == PARAM_REAL32
    assert defaults["NAV_DLL_ACT"].value == 0 and defaults["MPC_TILTMAX_AIR"].value == 45.0


def test_geo_round_trip() -> None:
    ref = GeoReference(47.397742, 8.545594, 488.0)
    lat, lon, alt = ref.to_global(250.0, -30.0, -10.0)
    assert lat > ref.lat_deg and lon < ref.lon_deg and alt == pytest.approx(498.0)
    n, e, d = ref.to_local(lat, lon, alt)
    assert (n, e, d) == pytest.approx((250.0, -30.0, -10.0), abs=1e-6)


def _step_answer(veh: object, speed: float, seconds: float) -> list[float]:
    """North speed every 0.1 s of an offline vehicle hovering in OFFBOARD, after a velocity step."""
    veh.hover((0.0, 0.0, -10.0))  # type: ignore[attr-defined]
    veh.offboard((speed, 0.0, 0.0))  # type: ignore[attr-defined]
    out = []
    for _ in range(round(seconds / 0.1)):
        veh.advance(0.1)  # type: ignore[attr-defined]
        veh.offboard((speed, 0.0, 0.0))  # type: ignore[attr-defined]
        out.append(veh.velocity_ned[0])  # type: ignore[attr-defined]
    return out


@pytest.mark.virtual  # an offline vehicle in simulated time
def test_offboard_velocity_is_flown_by_pxs_loop_late_and_short() -> None:
    from rtdpd.paper import paper_config
    from rtdpd.sim.vehicle import TestVehicle

    veh = TestVehicle(paper_config(), None, warmup_s=0.0)  # offline, simulated time; the cube's drag to take up
    v = _step_answer(veh, 8.0, 10.0)
    assert v[4] < 0.63 * 8.0  # PX4's loop lags: not at 63 % after 0.5 s
    assert 7.0 < v[-1] < 8.0  # and no drag feed-forward: still short after 10 s
    assert v[-1] > v[60]  # the integrator keeps taking up the drag
    assert abs(veh._ctrl.vel_int[0]) > 0.5  # which is where the drag compensation sits


@pytest.mark.virtual
def test_px4_velocity_gains_are_parameters() -> None:
    from rtdpd.config import Config
    from rtdpd.sim.vehicle import TestVehicle

    veh = TestVehicle(Config(), None, warmup_s=0.0)
    slow = _step_answer(veh, 5.0, 3.0)
    p = veh.params["MPC_XY_VEL_P_ACC"]
    assert p.value == pytest.approx(1.8) and p.type == PARAM_REAL32  # PX4's default, by PX4's name
    msg = veh.link.mav.param_set_encode(1, 1, b"MPC_XY_VEL_P_ACC", 4.0, PARAM_REAL32)
    veh._on_param_set(msg, 0.0)
    fast = _step_answer(veh, 5.0, 3.0)
    assert fast[5] > slow[5] + 0.3  # a stiffer loop, taken at once


@pytest.mark.parametrize(
    ("act", "critical", "emergency"),
    [(0, None, None), (1, Mode.RTL, Mode.RTL), (2, Mode.LAND, Mode.LAND), (3, Mode.RTL, Mode.LAND), (9, None, None)],
)
def test_battery_failsafe_actions_are_px4s(act: int, critical: Mode | None, emergency: Mode | None) -> None:
    # Failsafe::fromBatteryWarningActParam (commander/failsafe/failsafe.cpp)
    assert battery_failsafe_mode(act, BatteryWarning.LOW) is None
    assert battery_failsafe_mode(act, BatteryWarning.CRITICAL) is critical
    assert battery_failsafe_mode(act, BatteryWarning.EMERGENCY) is emergency


def test_battery_warning_thresholds_and_defaults() -> None:
    p = default_params()
    low, crit, emerg = (float(p[k].value) for k in ("BAT_LOW_THR", "BAT_CRIT_THR", "BAT_EMERGEN_THR"))
    assert (low, crit, emerg) == pytest.approx((0.15, 0.07, 0.05))
    assert p["COM_LOW_BAT_ACT"].value == 0 and p["COM_LOW_BAT_ACT"].type == PARAM_INT32
    assert battery_warning(0.15, low, crit, emerg) is BatteryWarning.NONE  # strictly below a threshold
    assert battery_warning(0.149, low, crit, emerg) is BatteryWarning.LOW
    assert battery_warning(0.069, low, crit, emerg) is BatteryWarning.CRITICAL
    assert battery_warning(0.0, low, crit, emerg) is BatteryWarning.EMERGENCY


@pytest.mark.virtual
def test_px4_timers_run_on_the_simulated_clock() -> None:
    """Offboard loss and the failsafe Hold count simulated seconds, however little wall time passed; after
    the loss a battery failsafe, and then a user's mode change, keep resumed set-points from restoring OFFBOARD."""
    from rtdpd.config import Config
    from rtdpd.sim.vehicle import ReceivedSetpoint, TestVehicle
    from rtdpd.sim.vehicle.link import mavlink

    veh = TestVehicle(Config(), "127.0.0.1:9", speed_factor=50.0, warmup_s=0.0)  # never started: no traffic
    setpoint = veh.link.mav.set_position_target_local_ned_encode(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x09C7, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
    )

    def at(sim_s: float) -> Mode:
        veh.sim_s = sim_s
        veh._control(0.01)
        return veh.mode

    try:
        veh.armed, veh.landed, veh.mode = True, False, Mode.OFFBOARD
        veh._hex.s[0], veh._hex.s[2] = 20.0, 5.0  # 20 m north of home, 5 m up
        veh._offboard.setpoint = ReceivedSetpoint(0.0, 0.0, 0x09C7, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
        veh._offboard.last_setpoint_sim = 0.0
        assert at(1.0) is Mode.OFFBOARD  # COM_OF_LOSS_T after the set-point: not yet lost
        assert at(1.01) is Mode.POSCTL and veh.mode_log[-1].sim_s == 1.01  # COM_OBL_RC_ACT = 0
        veh.params["COM_LOW_BAT_ACT"].value = 3
        veh._battery.soc = 0.06  # critical
        assert at(10.0) is Mode.HOLD and veh.battery_failsafe_active
        assert "Failsafe activated: entering Hold for 5 seconds" in veh.status_texts
        veh._on_setpoint(setpoint, 0.0)  # the companion is back: the battery failsafe stays
        assert at(14.99) is Mode.HOLD
        assert at(15.0) is Mode.RTL and veh.mode_log[-1].sim_s == 15.0  # COM_FAIL_ACT_T later
        veh._on_setpoint(setpoint, 0.0)
        assert at(15.5) is Mode.RTL
        assert veh.mode_change_from_gcs(Mode.HOLD) == 0 and not veh.battery_failsafe_active
        veh._on_setpoint(setpoint, 0.0)
        assert at(16.0) is Mode.HOLD  # a user's mode change is final too
    finally:
        veh.stop()


@pytest.mark.parametrize(
    ("airframe", "rotors", "mav_type"),
    [("f550", None, 13), ("sih_quadx", None, 2), ("sih_quadx", 8, 14), ("sih_quadx", 6, 13)],
)
def test_mav_type_follows_the_rotor_count_as_px4s(airframe: str, rotors: int | None, mav_type: int) -> None:
    """PX4's quad, hexa and octo airframes set MAV_TYPE 2, 13, 14; HEARTBEAT carries it."""
    from rtdpd.config import load_config, replace_in
    from rtdpd.sim.vehicle import TestVehicle

    cfg = load_config(airframe=airframe)
    if rotors is not None:
        cfg = replace_in(cfg, "airframe", rotor_count=rotors)
    veh = TestVehicle(cfg, "127.0.0.1:9", warmup_s=0.0)  # never started: no traffic
    try:
        sent: list[object] = []
        veh.link.send = sent.append  # type: ignore[method-assign]
        veh._send_heartbeat()
        assert veh.params["MAV_TYPE"].value == mav_type
        assert [m.get_type() for m in sent] == ["HEARTBEAT"]  # type: ignore[attr-defined]
        assert sent[0].type == mav_type and sent[0].autopilot == 12  # type: ignore[attr-defined]
        assert veh._hex.rotor_count == cfg.airframe.rotor_count
    finally:
        veh.stop()
