"""Daemon parts without a vehicle: flight log, power readings, systemd notify, request checks."""

from __future__ import annotations

import json
import math
import socket
from pathlib import Path

import pytest

from rtdpd.config import Config
from rtdpd.io.flightlog import COLUMNS, FlightLog, FlightLogError, read_flight_log
from rtdpd.io.notify import SystemdNotifier
from rtdpd.io.power import EnergyCounter, PowerSensorError, clean, line_parser
from rtdpd.service.control import handle_request
from rtdpd.service.daemon import Daemon, State


def test_flight_log_rows_unknowns_and_summary(tmp_path: Path) -> None:
    log = FlightLog(tmp_path, "f1")
    log.write({"t_s": 0.0, "phase": "transport", "current_a": None, "power_w": math.nan, "voltage_v": 16.2})
    log.write({"t_s": 0.1, "event": "replan at boundary 1", "sweep_ms": 0.21})
    log.close({"time_s": 1.0, "energy_source": "predicted"})
    cols = read_flight_log(tmp_path / "f1.csv")
    assert cols["current_a"] == [None, None] and cols["power_w"] == [None, None]  # unknown, never a number
    assert cols["voltage_v"][0] == 16.2 and cols["event"][1] == "replan at boundary 1"
    assert json.loads((tmp_path / "f1.json").read_text())["energy_source"] == "predicted"
    with pytest.raises(FlightLogError, match="cannot create"):
        FlightLog(tmp_path / "f1.csv", "nested")  # a file where a folder should be


def test_flight_log_survives_a_torn_last_line(tmp_path: Path) -> None:
    path = tmp_path / "crash.csv"
    path.write_text(",".join(COLUMNS) + "\n" + ",".join(["1"] + [""] * (len(COLUMNS) - 1)) + "\n2,trans")
    cols = read_flight_log(path)
    assert cols["t_s"] == [1.0]
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    with pytest.raises(FlightLogError, match="not an rtdpd flight log"):
        read_flight_log(tmp_path / "bad.csv")


def test_power_lines_and_energy() -> None:
    parse = line_parser("{voltage},{current}")
    assert parse("16.4,12.5") == (16.4, 12.5)
    assert line_parser("V={voltage} A={current} {_}")("V=15.9 A=3 t=12") == (15.9, 3.0)
    with pytest.raises(PowerSensorError, match="'garbage' does not match"):
        parse("garbage")
    with pytest.raises(PowerSensorError, match="must contain"):
        line_parser("{voltage}")
    assert clean(16.2, -1.0, 0.0).current_a is None and clean(16.2, -1.0, 0.0).power_w is None  # SITL's unknown
    assert clean(16.2, math.nan, 0.0).power_w is None
    counter = EnergyCounter(max_gap_s=1.0)
    for t in (0.0, 0.1, 0.2):
        counter.add(clean(16.0, 10.0, t))
    counter.add(clean(16.0, -1.0, 0.3))  # unknown breaks the run
    counter.add(clean(16.0, 10.0, 5.0))  # after a gap: a new start, nothing bridged
    assert counter.energy_j == pytest.approx(160.0 * 0.2) and counter.covered_s == pytest.approx(0.2)


def test_systemd_notify(tmp_path: Path) -> None:
    path = tmp_path / "notify.sock"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as server:
        server.bind(str(path))
        n = SystemdNotifier(str(path))
        n.notify(READY=1, STATUS="ready")
        assert server.recv(256) == b"READY=1\nSTATUS=ready"
        n.close()
    assert not SystemdNotifier("").enabled


@pytest.mark.parametrize(
    ("raw", "fragment"),
    [
        (b"{nope", "not JSON"),
        (b"[1, 2]", "must be a JSON object"),
        (b'{"cmd": "fly"}', "unknown cmd 'fly'"),
        (b'{"cmd": "status", "x": 1}', "unknown field(s) for status: x"),
        (b'{"cmd": "mission.start", "lambda": 1.5, "goal": [10, 0]}', "'lambda' must be within [0, 1]"),
        (b'{"cmd": "mission.start", "lambda": 0.5, "goal": [NaN, 0]}', "'goal[0]' must be a finite number"),
        (b'{"cmd": "mission.start", "lambda": 0.5, "goal": [10]}', "'goal' must be [north_m, east_m]"),
        (
            b'{"cmd": "mission.start", "lambda": 0.5, "goal": [10, 0], "takeoff": "yes"}',
            "'takeoff' must be true or false",
        ),
        (b'{"cmd": "mission.start", "lambda": 0.5, "goal": [10, 0]}', "no position telemetry"),
        (b'{"cmd": "mission.goal", "goal": [1, 2]}', "no transport in flight"),
        (b'{"cmd": "gripper", "action": "wiggle"}', "'action' must be grab, release or status"),
    ],
)
async def test_bad_requests_get_clear_errors_and_change_nothing(raw: bytes, fragment: str) -> None:
    daemon = Daemon(Config())
    reply = await handle_request(daemon, raw)
    assert reply["ok"] is False and fragment in reply["error"]
    assert daemon.state is State.IDLE and daemon.mission is None


async def test_serial_power_sensor_through_a_pty(tmp_path: Path) -> None:
    import asyncio
    import dataclasses
    import os
    import tty

    from rtdpd.config import PowerConfig
    from rtdpd.io.power import SerialPower

    master, slave = os.openpty()
    tty.setraw(slave)
    link = tmp_path / "ttyUSB0"
    link.symlink_to(os.ttyname(slave))
    sensor = SerialPower(dataclasses.replace(PowerConfig(), backend="serial", port=str(link)))
    await sensor.start()
    try:
        await asyncio.sleep(0.3)
        os.write(master, b"16.4,12.5\ngarbage\n16.3,-1\n")
        for _ in range(50):
            await asyncio.sleep(0.05)
            if sensor.bad_lines and sensor.latest is not None and sensor.latest.voltage_v == 16.3:
                break
        assert sensor.bad_lines == 1 and "'garbage' does not match" in (sensor.last_error or "")
        assert sensor.latest is not None and sensor.latest.current_a is None  # -1: unknown, not negative power
        os.close(master)  # unplugged
        for _ in range(50):
            await asyncio.sleep(0.05)
            if sensor.last_error and "ttyUSB0" in sensor.last_error:
                break
        assert "ttyUSB0" in (sensor.last_error or "")
    finally:
        await sensor.close()
        os.close(slave)


def test_plot_cli_draws_a_flight_log(tmp_path: Path) -> None:
    from rtdpd.cli import main

    log = FlightLog(tmp_path, "f")
    for i in range(50):
        log.write({"t_s": i * 0.1, "phase": "transport", "north_m": i * 0.5, "east_m": 0.0, "v_north_mps": 5.0,
                   "v_east_mps": 0.0, "sp_north_mps": 5.0, "sp_east_mps": 0.0, "predicted_power_w": 600.0,
                   "event": "replan at boundary 1" if i % 5 == 0 else None})  # fmt: skip
    log.close()
    out = tmp_path / "f.png"
    assert main(["plot", str(tmp_path / "f.csv"), "-o", str(out)]) == 0
    assert out.read_bytes()[:4] == b"\x89PNG"
    assert main(["plot", str(tmp_path / "missing.csv"), "-o", str(out)]) == 1
