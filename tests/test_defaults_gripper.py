"""After a release, a grab on the ground carries the payload again (the test vehicle's dynamics)."""

from __future__ import annotations

import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from rtdpd.config import Config, config_from_dict
from rtdpd.sim.epm import SimulatedEpm
from rtdpd.sim.vehicle import TestVehicle

PAYLOAD = config_from_dict({"payload": {"mass_kg": 0.586}})  # a mass: carried (payload.attached auto)


def _gripper(veh: TestVehicle, grab: bool) -> int | None:
    msg = veh.link.mav.command_long_encode(1, 1, mavlink.MAV_CMD_DO_GRIPPER, 0, 1, 1.0 if grab else 0.0, 0, 0, 0, 0, 0)
    return veh._cmd_gripper(msg, time.monotonic())


def test_a_grab_on_the_ground_carries_the_payload_again() -> None:
    veh = TestVehicle(PAYLOAD, None, warmup_s=0.0)
    full_kg = veh._hex.p.mass_kg
    assert veh.payload_attached and full_kg == 3.4 + 0.586
    _gripper(veh, grab=False)
    assert not veh.payload_attached and veh._hex.p.mass_kg == 3.4 and veh._ctrl.mass_kg == 3.4
    _gripper(veh, grab=True)  # the operator hung the next one on and grabbed
    assert veh.payload_attached and veh._hex.p.mass_kg == full_kg and veh._ctrl.mass_kg == full_kg
    assert veh._hex.p.payload_cd_area == PAYLOAD.payload.cd_area_m2 > 0.0


def test_a_grab_in_the_air_grips_nothing() -> None:
    veh = TestVehicle(PAYLOAD, None, warmup_s=0.0)
    veh.drop_payload()
    veh.landed = False  # flying: nothing hangs below to grip
    assert veh.attach_payload() is False and veh._hex.p.mass_kg == 3.4
    veh.landed = True
    assert veh.attach_payload() is True


def test_without_a_payload_configured_a_grab_adds_none() -> None:
    veh = TestVehicle(Config(), None, warmup_s=0.0)  # payload.attached auto, 0 kg: none
    assert not veh.payload_attached
    _gripper(veh, grab=True)
    assert not veh.payload_attached and veh._hex.p.payload_cd_area == 0.0


def test_the_serial_epm_tells_the_vehicle_of_a_grab(tmp_path: Path) -> None:
    veh = TestVehicle(PAYLOAD, None, warmup_s=0.0)
    with SimulatedEpm(tmp_path / "epm", held=True, on_release=veh.drop_payload, on_grab=veh.attach_payload) as epm:
        assert epm.answer("RELEASE\n") == "OK RELEASED\n" and not veh.payload_attached
        assert epm.answer("GRAB\n") == "OK GRABBED\n" and veh.payload_attached
