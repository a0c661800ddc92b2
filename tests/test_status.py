"""``rtdpd status`` tells the truth: the text a pilot reads (a pure function, every state), the
CLI's ``--json`` on the daemon's clients, and a real ``rtdpd serve`` that is still connecting
or waiting for health answering with that state.

Nothing here sleeps to synchronise: the end-to-end tests poll the control socket until the
state shows, with a generous bound so that a regression fails instead of hanging.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
from collections.abc import AsyncIterator, Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from support import free_udp_port
from support.serve import wait_status

from rtdpd.cli import main
from rtdpd.config import Config, replace_in
from rtdpd.service.control import ControlServer
from rtdpd.service.daemon import Daemon
from rtdpd.service.status_text import format_status, number
from rtdpd.sim.vehicle import TestVehicle

GUARD_S = 60.0  # only so that a regression fails instead of hanging; never a measured bound

CONNECTING: dict[str, Any] = {
    "state": "connecting",
    "reason": "connecting to udpin://0.0.0.0:14540",
    "link_url": "udpin://0.0.0.0:14540",
    "autopilot_found": False,
    "connected": False,
    "telemetry_age_s": None,
    "flight_mode": "UNKNOWN (stale)",
    "armed": None,
    "in_air": None,
    "battery_pct": None,
    "battery_v": None,
    "log_error": None,
    "gripper_error": None,
}

FLYING: dict[str, Any] = {
    **CONNECTING,
    "state": "transport",
    "reason": "offboard started",
    "autopilot_found": True,
    "connected": True,
    "telemetry_age_s": 0.02,
    "flight_mode": "OFFBOARD",
    "armed": True,
    "in_air": True,
    "battery_pct": 87.0,
    "battery_v": 15.93,
    "position_ned_m": [126.6, -0.0, -10.0],
    "speed_mps": 7.912,
    "setpoint_ned_mps": [8.1, 0.0, 0.0],
    "lambda": 0.7,
    "remaining_m": 123.44,
    "eta_s": 15.6,
    "replans": 126,
    "goal_ne_m": [250.0, 0.0],
    "energy_measured_j": 12345.6,
    "energy_predicted_j": 12001.0,
    "energy_source": "measured",
    "energy_j": 12345.6,
}

LAST_FLIGHT: dict[str, Any] = {
    "outcome": "arrived",
    "time_s": 35.904,
    "lambda": 0.7,
    "remaining_m": 0.123,
    "energy_source": "measured",
    "energy_j": 21820.4,
    "goal_ne_m": [250.0, 0.0],
    "settings": {"interval_m": 1.0},
}


def assert_readable(text: str) -> None:
    """No Python reprs, no bare lists, no signed zeros, no NaN: what a pilot should never read."""
    for bad in ("None", "nan", "inf", "[", "]", "-0.0", "{", "True", "False"):
        assert bad not in text, f"{bad!r} in status text:\n{text}"


# --------------------------------------------------------------------------- the text, state by state


def test_connecting_says_to_what() -> None:
    text = format_status(CONNECTING)
    assert text.splitlines() == [
        "connecting: connecting to udpin://0.0.0.0:14540",
        "link connecting to udpin://0.0.0.0:14540   armed —   in air —   mode —   battery —",
    ]
    assert_readable(text)


def test_waiting_for_health_names_the_failing_check() -> None:
    status = {
        **CONNECTING,
        "reason": "waiting for health: local position, home position not OK",
        "autopilot_found": True,
        "flight_mode": "HOLD (stale)",
        "armed": False,
        "in_air": False,
        "battery_pct": 100.0,
        "battery_v": 16.8,
    }
    lines = format_status(status).splitlines()
    assert lines[0] == "connecting: waiting for health: local position, home position not OK"
    assert lines[1] == (
        "link autopilot found, no position telemetry yet   armed no   in air no   mode HOLD (stale)   "
        "battery 100 % (16.8 V)"
    )
    assert_readable("\n".join(lines))


def test_flying_shows_the_transport_in_units() -> None:
    text = format_status(FLYING)
    assert text.splitlines() == [
        "transport: offboard started",
        "link connected   armed yes   in air yes   mode OFFBOARD   battery 87 % (15.9 V)",
        "λ 0.7   to B 123.4 m (goal 250 N 0 E)   speed 7.9 m/s   ETA 16 s   energy 12.3 kJ measured",
    ]
    assert_readable(text)


def test_the_battery_check_shows_its_prediction_and_a_reached_reserve() -> None:
    check = {"predicted": {"total_wh": 11.03}, "start_available_wh": 59.2, "margin": 1.1, "breach": None}
    line = format_status({**FLYING, "battery_check": check}).splitlines()[-1]
    assert line == "battery check: mission 11.0 Wh predicted (× 1.10 margin), 59.2 Wh above the reserve at the start"
    breach = {"used_wh": 2.0, "needed_wh": 5.3, "available_wh": 0.7, "basis": "remaining charge"}
    line = format_status({**FLYING, "battery_check": {**check, "breach": breach}}).splitlines()[-1]
    assert line.endswith("; reserve reached (remaining charge): 5.3 Wh needed, 0.7 Wh left")


def test_lost_link_says_for_how_long() -> None:
    status = {**FLYING, "connected": False, "telemetry_age_s": 3.24, "flight_mode": "OFFBOARD (stale)"}
    line = format_status(status).splitlines()[1]
    assert line.startswith("link lost for 3.2 s   ") and "mode OFFBOARD (stale)" in line


def test_unknown_current_says_the_energy_is_predicted() -> None:
    status = {
        **FLYING,
        "energy_measured_j": None,
        "energy_source": "predicted: the power sensor gave no current",
        "energy_j": 12001.0,
    }
    assert format_status(status).splitlines()[2].endswith("energy 12.0 kJ predicted")


def test_unknowns_in_flight_are_dashes() -> None:
    """Take-off: no mission figures yet; a vehicle hovering still (no ETA); -0.0 and NaN."""
    status = {
        **FLYING,
        "state": "takeoff",
        "reason": "take-off to 10 m",
        "remaining_m": None,
        "eta_s": None,
        "speed_mps": -0.0,
        "goal_ne_m": [float("nan"), 0.0],
        "energy_j": None,
        "energy_source": None,
        "battery_pct": None,
        "battery_v": None,
    }
    text = format_status(status)
    assert text.splitlines()[2] == "λ 0.7   to B —   speed 0.0 m/s   ETA —   energy —"
    assert text.splitlines()[1].endswith("battery —")
    assert_readable(text)


def test_idle_shows_the_last_flight() -> None:
    status = {
        **FLYING,
        "state": "idle",
        "reason": "mission complete",
        "flight_mode": "HOLD",
        "last_flight": LAST_FLIGHT,
        "log_error": "flight log /var/lib/rtdpd/flights: disk full",
    }
    for key in ("lambda", "remaining_m", "eta_s", "replans", "goal_ne_m"):
        del status[key]  # the daemon sends these only while a mission runs
    lines = format_status(status).splitlines()
    assert lines[0] == "idle: mission complete"
    assert lines[2] == "last flight: arrived   35.9 s   21.8 kJ measured   λ 0.7   0.12 m from B"
    assert lines[3] == "flight log: flight log /var/lib/rtdpd/flights: disk full"
    assert_readable("\n".join(lines))


def test_a_real_unstarted_daemon_reads_well() -> None:
    """The dict the daemon really sends before it has connected, not one written for the test."""
    status = Daemon(Config()).status()
    assert status["armed"] is None and status["autopilot_found"] is False and status["connected"] is False
    text = format_status(status)
    assert text.splitlines()[0] == "connecting: starting"
    assert f"not connected ({Config().link.url})" in text
    assert_readable(text)


@pytest.mark.parametrize(
    ("value", "unit", "digits", "text"),
    [(-0.0, "m", 1, "0.0 m"), (-0.04, "m/s", 1, "0.0 m/s"), (None, "s", 0, "—"), (True, "", 1, "—"), (2.5, "", 0, "2")],
)
def test_number(value: Any, unit: str, digits: int, text: str) -> None:
    assert number(value, unit, digits) == text


# --------------------------------------------------------------------------- --json on the clients


@pytest.fixture
async def unstarted(tmp_path: Path) -> AsyncIterator[str]:
    """A real control socket around a daemon that never connects (it stays CONNECTING)."""
    cfg = replace_in(Config(), "service", socket_path=str(tmp_path / "c.sock"))
    server = ControlServer(Daemon(cfg), cfg.service.socket_path)
    await server.start()
    yield cfg.service.socket_path
    await server.close()


async def cli(*argv: str) -> int:
    return await asyncio.to_thread(main, list(argv))


async def test_abort_while_idle_says_there_is_nothing_to_abort(
    unstarted: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert await cli("mission", "abort", "--socket", unstarted) == 0
    assert capsys.readouterr().out == "nothing to abort: no mission is running\n"
    for argv in (
        ("mission", "abort", "--socket", unstarted, "--json"),
        ("mission", "--json", "abort", "--socket", unstarted),
    ):
        assert await cli(*argv) == 0
        reply = json.loads(capsys.readouterr().out)
        assert reply == {"ok": True, "state": "connecting", "result": "nothing to abort: no mission is running"}


@pytest.mark.parametrize(
    ("argv", "error"),
    [
        (("mission", "start", "--lambda", "0.5", "--goal", "50,0", "--takeoff"), "the daemon is not ready yet"),
        (("mission", "lambda", "0.4"), "no transport in flight (connecting)"),
        (("mission", "goal", "30,5"), "no transport in flight (connecting)"),
        (("gripper", "release"), "the daemon is not connected yet: no gripper"),
    ],
)
async def test_a_refusal_with_json_prints_the_reply_and_exits_1(
    argv: tuple[str, ...], error: str, unstarted: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert await cli(*argv, "--socket", unstarted, "--json") == 1
    out, err = capsys.readouterr()
    reply = json.loads(out)
    assert reply["ok"] is False and reply["error"].startswith(error)
    assert err == f"rtdpd: error: the daemon refused: {reply['error']}\n"
    assert await cli(*argv, "--socket", unstarted) == 1  # the same without --json: nothing on stdout
    out, err = capsys.readouterr()
    assert out == "" and error in err


async def test_status_json_keeps_every_field(unstarted: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert await cli("status", "--socket", unstarted, "--json") == 0
    status = json.loads(capsys.readouterr().out)
    assert {"state", "reason", "link_url", "autopilot_found", "connected", "armed", "battery_pct"} <= set(status)
    assert status["state"] == "connecting"


# --------------------------------------------------------------------------- a real serve, no vehicle yet


def serve_config(tmp_path: Path, port: int) -> Path:
    path = tmp_path / "rtdpd.yaml"
    data = {
        "link": {"url": f"udpin://127.0.0.1:{port}", "connect_timeout_s": 600.0, "health_timeout_s": 600.0},
        "service": {"socket_path": str(tmp_path / "rtdpd.sock"), "log_dir": str(tmp_path / "flights")},
    }
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture
def serve(tmp_path: Path) -> Iterator[tuple[int, str]]:
    """``rtdpd serve`` in its own process on a free loopback port; SIGTERM must end it cleanly."""
    port = free_udp_port()
    config = serve_config(tmp_path, port)
    err = open(tmp_path / "serve.stderr", "wb")  # noqa: SIM115  (the child writes it; closed below)
    proc = subprocess.Popen(
        [sys.executable, "-m", "rtdpd", "serve", "--config", str(config), "--json-logs"],
        stdout=subprocess.DEVNULL,
        stderr=err,
        env={k: v for k, v in os.environ.items() if k != "NOTIFY_SOCKET"},
    )
    try:
        yield port, str(tmp_path / "rtdpd.sock")
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(GUARD_S) == 0, (tmp_path / "serve.stderr").read_text()[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        err.close()


def status_text(socket_path: str, capsys: pytest.CaptureFixture[str]) -> str:
    assert main(["status", "--socket", socket_path]) == 0
    return capsys.readouterr().out


def test_status_of_a_serve_that_no_autopilot_answers(
    serve: tuple[int, str], capsys: pytest.CaptureFixture[str]
) -> None:
    port, sock = serve
    url = f"udpin://127.0.0.1:{port}"
    status = wait_status(
        sock, lambda s: s["reason"].startswith("connecting to"), "serve to connect", GUARD_S, period_s=0.05
    )
    assert status["state"] == "connecting" and status["reason"] == f"connecting to {url}"
    assert status["connected"] is False and status["autopilot_found"] is False and status["armed"] is None
    text = status_text(sock, capsys)
    assert text.splitlines()[:2] == [
        f"connecting: connecting to {url}",
        f"link connecting to {url}   armed —   in air —   mode —   battery —",
    ]
    assert_readable(text)
    # The journal's first line: what runs, on which configuration, over which link.
    first = json.loads((Path(sock).parent / "serve.stderr").read_text().splitlines()[0])
    assert first["event"] == "service.start" and first["link"] == url and first["version"], first
    assert first["config"] == str(Path(sock).parent / "rtdpd.yaml") and first["airframe"] == "DJI F550"


@pytest.mark.realtime
def test_status_of_a_serve_whose_vehicle_never_becomes_healthy(
    serve: tuple[int, str], capsys: pytest.CaptureFixture[str]
) -> None:
    port, sock = serve
    with TestVehicle(Config(), f"127.0.0.1:{port}", warmup_s=3600.0):  # its estimator never converges
        status = wait_status(
            sock, lambda s: s["reason"].startswith("waiting for health: "), "the health check", GUARD_S, period_s=0.05
        )
        assert status["state"] == "connecting" and status["autopilot_found"] is True
        assert "local position" in status["reason"] and status["reason"].endswith(" not OK")
        text = status_text(sock, capsys)
        lines = text.splitlines()
        assert lines[0].startswith("connecting: waiting for health: ") and "local position" in lines[0]
        assert lines[1].startswith("link autopilot found, no position telemetry yet   ")
        assert_readable(text)
