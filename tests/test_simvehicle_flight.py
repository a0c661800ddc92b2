"""The documented path, as a user types it: ``rtdpd sim-vehicle --param COM_OBL_RC_ACT=4``, then
``rtdpd serve``, then ``rtdpd mission start --goal -200,0 --takeoff --land`` (docs/_notes/simvehicle.md).

Real time: the two commands are processes of their own (the real MAVSDK between them), the mission
is started through the CLI's entry point. Judged on the daemon's status and its flight log.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from vehicle_flows import free_udp_port

from rtdpd.cli import main
from rtdpd.errors import ControlError
from rtdpd.io.flightlog import read_flight_log
from rtdpd.service.control import request

GUARD_S = 90.0  # bound on each wait; a healthy run needs ~45 s in all


def _spawn(args: list[str], out: Path) -> subprocess.Popen[bytes]:
    with open(out, "wb") as sink:  # the child keeps its own descriptor
        return subprocess.Popen(
            [sys.executable, "-m", "rtdpd", *args],
            stdout=sink,
            stderr=subprocess.STDOUT,
            env={k: v for k, v in os.environ.items() if k != "NOTIFY_SOCKET"},
        )


def _stop(proc: subprocess.Popen[bytes]) -> int:
    if proc.poll() is None:
        proc.terminate()
    try:
        return proc.wait(20)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait(10)


def _status(sock: str) -> dict[str, Any] | None:
    try:
        reply = request(sock, {"cmd": "status"}, timeout_s=5.0)
    except ControlError:  # serve is still starting Python
        return None
    return reply.get("status") if reply.get("ok") else None


def _until(
    sock: str, ok: Callable[[dict[str, Any]], bool], what: str, procs: list[subprocess.Popen[bytes]]
) -> dict[str, Any]:
    deadline = time.monotonic() + GUARD_S
    last = None
    while time.monotonic() < deadline:
        assert all(p.poll() is None for p in procs), f"a process ended while waiting for {what}"
        last = _status(sock)
        if last is not None and ok(last):
            return last
        time.sleep(0.1)  # polling period, not a synchronisation
    raise AssertionError(f"timed out waiting for {what}; last status: {last}")


@pytest.fixture
def sim_and_serve(tmp_path: Path) -> Iterator[tuple[str, Path, list[subprocess.Popen[bytes]]]]:
    port = free_udp_port()
    config = tmp_path / "sim.yaml"
    config.write_text(
        yaml.safe_dump(
            {
                "link": {"url": f"udpin://127.0.0.1:{port}"},
                "service": {"socket_path": str(tmp_path / "rtdpd.sock"), "log_dir": str(tmp_path / "flights")},
            }
        )
    )
    vehicle = _spawn(
        ["sim-vehicle", "--listen", f"127.0.0.1:{port}", "--warmup", "1", "--param", "COM_OBL_RC_ACT=4"],
        tmp_path / "sim-vehicle.out",
    )
    serve = _spawn(["serve", "--config", str(config)], tmp_path / "serve.err")
    try:
        yield str(config), tmp_path, [vehicle, serve]
    finally:
        assert _stop(serve) == 0, (tmp_path / "serve.err").read_text()[-3000:]
        assert _stop(vehicle) == 0, (tmp_path / "sim-vehicle.out").read_text()[-3000:]


def test_sim_vehicle_param_serve_and_a_mission_south(
    sim_and_serve: tuple[str, Path, list[subprocess.Popen[bytes]]], capsys: pytest.CaptureFixture[str]
) -> None:
    config, tmp, procs = sim_and_serve
    sock = str(tmp / "rtdpd.sock")
    # serve reads COM_OBL_RC_ACT = 4 (Land) as set by --param, and so goes idle instead of refusing
    _until(sock, lambda s: s["state"] == "idle", "serve to accept the vehicle", procs)
    said = (tmp / "sim-vehicle.out").read_text()
    assert "parameters set: COM_OBL_RC_ACT = 4 (INT32)" in said and "note: COM_OBL_RC_ACT" not in said
    events = [json.loads(line) for line in (tmp / "serve.err").read_text().splitlines() if line.startswith("{")]
    read = [e for e in events if e.get("event") == "link.params_ok"]
    assert read and read[0]["COM_OBL_RC_ACT"] == 4, read  # an INT32 4, not 1082130432

    assert main(["mission", "start", "--goal", "-200,0", "--takeoff", "--land", "--config", config]) == 0
    assert capsys.readouterr().out.startswith("mission started")
    _until(sock, lambda s: s["state"] != "idle", "the mission to start", procs)
    done = _until(
        sock,
        lambda s: s["state"] == "idle" and s.get("armed") is False and "last_flight" in s,
        "the vehicle to land and disarm",
        procs,
    )
    summary = done["last_flight"]
    assert summary["arrived"] is True, summary
    logs = sorted((tmp / "flights").glob("*.csv"))
    assert len(logs) == 1
    log = read_flight_log(logs[0])
    north, east, down = (float(log[k][-1]) for k in ("north_m", "east_m", "down_m"))
    assert math.hypot(north + 200.0, east) < 1.0, (north, east)  # landed at B, 200 m south of A
    assert abs(down) < 0.5  # on the ground
    assert min(float(n) for n in log["north_m"]) > -201.0  # no overshoot past B to speak of
