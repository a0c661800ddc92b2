"""Gripper backends: the serial EPM through a pseudo-terminal pair, MAVLink through the test
vehicle, the virtual EPM the daemon's tests use, and the absent gripper."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from support import free_udp_port
from vehicle_flows import connect

from rtdpd.config import Config, GripperConfig
from rtdpd.errors import DeviceError
from rtdpd.io.device import DeviceHealth
from rtdpd.io.gripper import (
    GripperError,
    GripperState,
    MavlinkGripper,
    NoGripper,
    SerialGripper,
    VirtualGripper,
    open_gripper,
)
from rtdpd.sim.epm import SimulatedEpm
from rtdpd.sim.vehicle import TestVehicle


class FakeArduino(SimulatedEpm):
    """The EPM's Arduino at the far end of a pty (like /dev/ttyACM0), saying whatever ``answer``
    scripts for each line: garbage, a wrong prefix, or nothing at all (None)."""

    def __init__(self, link: Path, answer: Callable[[str], str | None]) -> None:
        self._script = answer  # before the pty's thread starts asking
        super().__init__(link)

    def answer(self, line: str) -> str | None:
        return self._script(line)

    def unplug(self) -> None:
        self.close()


def epm(command: str) -> str:
    state = {"GRAB": "OK GRABBED\n", "RELEASE": "OK RELEASED\n"}
    return state.get(command, "OK RELEASED\n" if command == "STATUS" else "ERR unknown command\n")


@pytest.fixture
def port_path(tmp_path: Path) -> Path:
    return tmp_path / "ttyACM0"


@pytest.fixture
def arduino(port_path: Path) -> Iterator[FakeArduino]:
    dev = FakeArduino(port_path, epm)
    yield dev
    dev.unplug()


def _cfg(port: Path, reply_timeout_s: float = 0.3) -> GripperConfig:
    return dataclasses.replace(
        GripperConfig(), backend="serial", port=str(port), reply_timeout_s=reply_timeout_s, reopen_interval_s=0.0
    )


async def test_serial_open_asks_status_then_grab_release(arduino: FakeArduino, port_path: Path) -> None:
    g = SerialGripper(_cfg(port_path))
    assert not g.health().ok and g.latest is None  # never checked: not known to work
    opened = await g.open()
    assert opened.state is GripperState.RELEASED and g.state is GripperState.RELEASED
    grabbed = await g.grab()
    assert grabbed.state is GripperState.GRABBED and grabbed.reply == "GRABBED" and grabbed.settle_s == 0.75
    assert g.latest is grabbed and grabbed.age_s(grabbed.t_s + 2.0) == 2.0
    released = await g.release()
    assert released.state is GripperState.RELEASED and released.settle_s == 1.2
    assert (await g.status()).state is GripperState.RELEASED
    assert arduino.lines == ["STATUS", "GRAB", "RELEASE", "STATUS"]
    health = g.health()
    assert health.ok and health.error is None and health.last_ok_at_s == g.latest.t_s
    await g.close()
    await g.close()  # twice is fine


async def test_serial_timeout_refusal_and_unknown_reply(port_path: Path) -> None:
    answers = {"GRAB": None, "RELEASE": "ERR coil open\n", "STATUS": "HELLO WORLD\n"}
    dev = FakeArduino(port_path, answers.get)
    try:
        g = SerialGripper(_cfg(port_path))
        with pytest.raises(GripperError, match=r"did not answer 'GRAB' within 0.3 s \(gripper.reply_timeout_s\)"):
            await g.grab()
        with pytest.raises(GripperError, match="refused 'RELEASE': ERR coil open"):
            await g.release()
        assert g.health().error == "gripper refused 'RELEASE': ERR coil open" and not g.health().ok
        with pytest.raises(GripperError, match="unknown line 'HELLO WORLD'"):
            await g.status()
        assert g.state is GripperState.UNKNOWN and g.latest is None
        await g.close()
    finally:
        dev.unplug()


async def test_open_fails_with_what_to_check(port_path: Path) -> None:
    g = SerialGripper(_cfg(port_path))  # nothing plugged in
    assert g.open_timeout_s == pytest.approx(3 * 0.3 + 1.0)  # three STATUS tries and the port's opening
    with pytest.raises(GripperError, match=r"check at start failed: cannot open .*ttyACM0.* is the Arduino plugged in"):
        await g.open()
    assert not g.health().ok and "ttyACM0" in (g.health().error or "")
    assert issubclass(GripperError, DeviceError)
    silent = FakeArduino(port_path, lambda _: None)
    try:
        g = SerialGripper(_cfg(port_path, reply_timeout_s=0.05))
        with pytest.raises(GripperError, match=r"did not answer 'STATUS' .* \(3 tries: an Arduino resets"):
            await g.open()
        assert silent.lines == ["STATUS"] * 3
        await g.close()
    finally:
        silent.unplug()


async def test_open_survives_an_arduino_that_misses_the_first_status(port_path: Path) -> None:
    asked: list[str] = []

    def booting(command: str) -> str | None:  # the bootloader swallows the first command
        asked.append(command)
        return None if len(asked) == 1 else epm(command)

    dev = FakeArduino(port_path, booting)
    try:
        g = SerialGripper(_cfg(port_path, reply_timeout_s=0.1))
        assert (await g.open()).state is GripperState.RELEASED and g.health().ok
        assert asked == ["STATUS", "STATUS"]
        await g.close()
    finally:
        dev.unplug()


async def test_serial_unplug_and_replug(port_path: Path) -> None:
    dev = FakeArduino(port_path, epm)
    g = SerialGripper(_cfg(port_path))
    assert (await g.grab()).state is GripperState.GRABBED
    dev.unplug()
    with pytest.raises(GripperError, match=r"ttyACM0"):
        await g.release()
    with pytest.raises(GripperError, match=r"ttyACM0"):  # still unplugged: cannot reopen
        await g.release()
    assert not g.health().ok and g.state is GripperState.GRABBED  # as last known
    dev = FakeArduino(port_path, epm)  # plugged back in
    try:
        assert (await g.release()).state is GripperState.RELEASED
        assert g.health().ok and "ttyACM0" in (g.health().error or "")  # the last error stays on record
    finally:
        await g.close()
        dev.unplug()


async def test_virtual_gripper_records_fails_and_unplugs() -> None:
    cfg = dataclasses.replace(GripperConfig(), backend="virtual", magnetise_s=0.5, release_s=0.9)
    g = open_gripper(cfg)
    assert isinstance(g, VirtualGripper)
    assert (await g.open()).state is GripperState.RELEASED
    grabbed = await g.grab()
    assert (grabbed.state, grabbed.settle_s, g.held) == (GripperState.GRABBED, 0.5, True)
    g.fail_next("coil open")
    with pytest.raises(GripperError, match="refused 'RELEASE': ERR coil open"):
        await g.release()
    assert g.held and g.state is GripperState.GRABBED and not g.health().ok
    g.unplug()
    with pytest.raises(GripperError, match="unplugged"):
        await g.release()
    g.replug()
    assert (await g.status()).state is GripperState.GRABBED  # an EPM holds without power
    released = await g.release()
    assert released.settle_s == 0.9 and not g.held and g.health().ok
    assert g.commands == ["STATUS", "GRAB", "RELEASE", "STATUS", "RELEASE"]  # not the one sent unplugged
    g.fail_next("brown-out")
    with pytest.raises(GripperError, match=r"check at start failed: .*brown-out"):
        await g.open()
    await g.close()


async def test_no_gripper_refuses_and_serial_needs_a_port() -> None:
    g = open_gripper(GripperConfig())
    assert isinstance(g, NoGripper) and g.health().ok
    assert (await g.open()).state is GripperState.ABSENT
    with pytest.raises(GripperError, match=r"gripper\.backend: none"):
        await g.grab()
    assert (await g.status()).state is GripperState.ABSENT
    with pytest.raises(GripperError, match=r"gripper\.port"):
        SerialGripper(dataclasses.replace(GripperConfig(), backend="serial"))


def test_device_health_as_dict_gives_ages() -> None:
    h = DeviceHealth("gripper serial /dev/ttyACM0", False, "refused", error_at_s=10.0, last_ok_at_s=4.0)
    assert h.as_dict(now=12.5) == {
        "device": "gripper serial /dev/ttyACM0",
        "ok": False,
        "error": "refused",
        "error_age_s": 2.5,
        "last_ok_age_s": 8.5,
    }
    assert DeviceHealth("x", False).as_dict(now=1.0)["error_age_s"] is None


@pytest.mark.realtime
async def test_mavlink_gripper_through_the_test_vehicle() -> None:
    port = free_udp_port()
    with TestVehicle(Config(), f"127.0.0.1:{port}", warmup_s=0.2) as vehicle:
        async with connect(f"udpin://127.0.0.1:{port}") as drone:
            g = open_gripper(dataclasses.replace(GripperConfig(), backend="mavlink"), drone.system)
            assert isinstance(g, MavlinkGripper)
            assert not (await g.open()).confirmed  # MAVLink has no gripper state to ask
            result = await g.grab()
            assert result.confirmed and result.state is GripperState.GRABBED
            assert vehicle.gripper_grabbed is True
            vehicle.params["PD_GRIPPER_EN"].value = 0  # PX4 without a gripper never answers
            with pytest.raises(GripperError, match="TIMEOUT"):
                await g.release()
            assert "TIMEOUT" in (g.health().error or "")
