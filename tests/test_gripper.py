"""Gripper backends: the serial EPM through a pseudo-terminal pair, MAVLink through the test
vehicle, and the absent gripper."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import os
import threading
import tty
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from vehicle_flows import connect, free_udp_port

from rtdpd.config import Config, GripperConfig
from rtdpd.io.gripper import GripperError, GripperState, MavlinkGripper, NoGripper, SerialGripper, open_gripper
from rtdpd.sim.vehicle import TestVehicle


class FakeArduino:
    """The EPM's Arduino at the far end of a pty, reachable at a stable symlink (like /dev/ttyACM0)."""

    def __init__(self, link: Path, answer: Callable[[str], str | None]) -> None:
        self.link, self.answer = link, answer
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        with contextlib.suppress(FileNotFoundError):
            link.unlink()
        link.symlink_to(os.ttyname(self.slave))
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        buf = b""
        while True:
            try:
                chunk = os.read(self.master, 256)
            except OSError:
                return
            if not chunk:
                return
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                text = line.decode().strip()
                self.lines.append(text)
                reply = self.answer(text)
                if reply is not None:
                    try:
                        os.write(self.master, reply.encode())
                    except OSError:  # unplugged meanwhile
                        return

    def unplug(self) -> None:
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        with contextlib.suppress(FileNotFoundError):
            self.link.unlink()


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


def _cfg(port: Path, **kw: object) -> GripperConfig:
    return dataclasses.replace(
        GripperConfig(), backend="serial", port=str(port), reply_timeout_s=0.3, reopen_interval_s=0.05, **kw
    )


async def test_serial_grab_release_status(arduino: FakeArduino, port_path: Path) -> None:
    g = SerialGripper(_cfg(port_path))
    grabbed = await g.grab()
    assert grabbed.state is GripperState.GRABBED and grabbed.reply == "GRABBED" and grabbed.settle_s == 0.75
    released = await g.release()
    assert released.state is GripperState.RELEASED and released.settle_s == 1.2
    assert (await g.status()).state is GripperState.RELEASED
    assert arduino.lines == ["GRAB", "RELEASE", "STATUS"]
    await g.close()


async def test_serial_timeout_refusal_and_unknown_reply(port_path: Path) -> None:
    answers = {"GRAB": None, "RELEASE": "ERR coil open\n", "STATUS": "HELLO WORLD\n"}
    dev = FakeArduino(port_path, answers.get)
    try:
        g = SerialGripper(_cfg(port_path))
        with pytest.raises(GripperError, match=r"did not answer 'GRAB' within 0.3 s \(gripper.reply_timeout_s\)"):
            await g.grab()
        with pytest.raises(GripperError, match="refused 'RELEASE': ERR coil open"):
            await g.release()
        with pytest.raises(GripperError, match="unknown line 'HELLO WORLD'"):
            await g.status()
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
    dev = FakeArduino(port_path, epm)  # plugged back in
    try:
        await asyncio.sleep(0.06)  # gripper.reopen_interval_s
        assert (await g.release()).state is GripperState.RELEASED
    finally:
        await g.close()
        dev.unplug()


async def test_no_gripper_refuses_and_serial_needs_a_port() -> None:
    g = open_gripper(GripperConfig())
    assert isinstance(g, NoGripper)
    with pytest.raises(GripperError, match=r"gripper\.backend: none"):
        await g.grab()
    assert (await g.status()).state is GripperState.ABSENT
    with pytest.raises(GripperError, match=r"gripper\.port"):
        SerialGripper(dataclasses.replace(GripperConfig(), backend="serial"))


async def test_mavlink_gripper_through_the_test_vehicle() -> None:
    port = free_udp_port()
    with TestVehicle(Config(), f"127.0.0.1:{port}", warmup_s=0.2) as vehicle:
        async with connect(f"udpin://127.0.0.1:{port}") as drone:
            g = open_gripper(dataclasses.replace(GripperConfig(), backend="mavlink"), drone.system)
            assert isinstance(g, MavlinkGripper)
            result = await g.grab()
            assert result.confirmed and result.state is GripperState.GRABBED
            assert vehicle.gripper_grabbed is True
            vehicle.params["PD_GRIPPER_EN"].value = 0  # PX4 without a gripper never answers
            with pytest.raises(GripperError, match="TIMEOUT"):
                await g.release()
