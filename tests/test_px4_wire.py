"""PX4 wire facts of the test vehicle, without a network."""

from __future__ import annotations

import itertools
import struct

import pytest

from rtdpd.physics.geo import GeoReference
from rtdpd.sim.vehicle.px4 import PARAM_INT32, PARAM_REAL32, Mode, Param, default_params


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


def test_offboard_velocity_steps_are_acceleration_and_jerk_limited() -> None:
    from rtdpd.config import Config
    from rtdpd.sim.vehicle import ReceivedSetpoint, TestVehicle

    veh = TestVehicle(Config(), "127.0.0.1:9", warmup_s=0.0)  # never started: no traffic
    try:
        veh._offboard.setpoint = ReceivedSetpoint(0.0, 0.0, 0x09C7, (0.0, 0.0, 0.0), (5.0, 0.0, 0.0), 0.0)
        dt, v, a = 0.01, [0.0], [0.0]
        for _ in range(400):
            v.append(veh._offboard_velocity(dt)[0])
            a.append((v[-1] - v[-2]) / dt)
        acc = veh.params["MPC_ACC_HOR"].value
        jerk = veh.params["MPC_JERK_MAX"].value
        assert max(a) <= acc + 1e-9  # never faster than MPC_ACC_HOR
        assert max(abs(a2 - a1) / dt for a1, a2 in itertools.pairwise(a)) <= jerk + 1e-6
        assert v[30] < 1.5 and abs(v[-1] - 5.0) < 0.01  # not followed instantly, but followed
    finally:
        veh.stop()
