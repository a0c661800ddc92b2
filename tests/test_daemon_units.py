"""Daemon parts without a vehicle: systemd notify, request checks, plotting a flight log (the flight
log and the power sensors have test_flightlog.py and test_devices.py)."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from rtdpd.config import Config
from rtdpd.io.flightlog import FlightLog
from rtdpd.io.notify import SystemdNotifier
from rtdpd.service.control import handle_request
from rtdpd.service.daemon import Daemon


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
        (b'{"cmd": "mission.start", "lambda": 0.5, "goal": [10, 0]}', "not ready yet"),
        (b'{"cmd": "mission.goal", "goal": [1, 2]}', "no transport in flight"),
        (b'{"cmd": "gripper", "action": "wiggle"}', "'action' must be grab, release or status"),
    ],
)
async def test_bad_requests_get_clear_errors_and_change_nothing(raw: bytes, fragment: str) -> None:
    daemon = Daemon(Config())  # never started: no vehicle
    before = daemon.state
    reply = await handle_request(daemon, raw)
    assert reply["ok"] is False and fragment in reply["error"]
    assert daemon.state is before and daemon.mission is None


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
    assert main(["plot", str(tmp_path / "missing.csv"), "-o", str(out)]) == 2  # a file that cannot be read: usage
