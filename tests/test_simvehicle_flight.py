"""The documented path, as a user types it: ``rtdpd sim-vehicle --param COM_OBL_RC_ACT=4``, then
``rtdpd serve``, then ``rtdpd mission start --goal -200,0 --takeoff --land`` (docs/test-vehicle.md),
here with a shorter mission (20 m south at 2.5 m, a 0.5 s dwell at B) to keep the real-time tier short.

Real time: the two commands are processes of their own (the real MAVSDK between them), the mission
is started through the CLI's entry point. Judged on the daemon's status and its flight log.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from support import free_udp_port
from support.serve import wait_status

from rtdpd.cli import main
from rtdpd.io.flightlog import read_flight_log

pytestmark = pytest.mark.realtime  # flies the test vehicle through MAVSDK in real time

GUARD_S = 90.0  # bound on each wait; a healthy run needs ~20 s in all
GOAL_N = -20.0  # m: south of A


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


@pytest.fixture
def sim_and_serve(tmp_path: Path) -> Iterator[tuple[str, Path, list[subprocess.Popen[bytes]]]]:
    port = free_udp_port()
    config = tmp_path / "sim.yaml"
    config.write_text(
        yaml.safe_dump(
            {
                "link": {"url": f"udpin://127.0.0.1:{port}"},
                "service": {
                    "socket_path": str(tmp_path / "rtdpd.sock"),
                    "log_dir": str(tmp_path / "flights"),
                    "takeoff_altitude_m": 2.5,
                },
                "mission": {"handback_dwell_s": 0.5},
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
        codes = {"serve": _stop(serve), "sim-vehicle": _stop(vehicle)}
        for name in ("sim-vehicle.out", "serve.err"):  # pytest shows it only for a failure
            print(f"--- {name}:\n" + (tmp_path / name).read_text(errors="replace")[-6000:])
    assert codes == {"serve": 0, "sim-vehicle": 0}  # both end cleanly on SIGTERM


def test_sim_vehicle_param_serve_and_a_mission_south(
    sim_and_serve: tuple[str, Path, list[subprocess.Popen[bytes]]], capsys: pytest.CaptureFixture[str]
) -> None:
    config, tmp, procs = sim_and_serve
    sock = str(tmp / "rtdpd.sock")
    # serve reads COM_OBL_RC_ACT = 4 (Land) as set by --param, and so goes idle instead of refusing
    wait_status(sock, lambda s: s["state"] == "idle", "serve to accept the vehicle", GUARD_S, procs)
    said = (tmp / "sim-vehicle.out").read_text()
    assert "parameters set: COM_OBL_RC_ACT = 4 (INT32)" in said and "note: COM_OBL_RC_ACT" not in said

    assert main(["mission", "start", "--goal", f"{GOAL_N:g},0", "--takeoff", "--land", "--config", config]) == 0
    assert capsys.readouterr().out.startswith("mission started")
    wait_status(sock, lambda s: s["state"] != "idle", "the mission to start", GUARD_S, procs)
    done = wait_status(
        sock,
        lambda s: s["state"] == "idle" and s.get("armed") is False and "last_flight" in s,
        "the vehicle to land and disarm",
        GUARD_S,
        procs,
    )
    summary = done["last_flight"]
    assert summary["arrived"] is True, summary
    read = [e for e in _journal(tmp / "serve.err") if e.get("event") == "link.params_ok"]
    assert read and read[0]["COM_OBL_RC_ACT"] == 4, read  # serve read an INT32 4, not 1082130432
    logs = sorted((tmp / "flights").glob("*.csv"))
    assert len(logs) == 1, logs
    log = read_flight_log(logs[0])
    rows = [r for r in zip(log["north_m"], log["east_m"], log["down_m"], strict=True) if None not in r]
    north, east, down = rows[-1]
    assert math.hypot(north - GOAL_N, east) < 1.0 and abs(down) < 0.5, rows[-1]  # down at B, 20 m south of A
    assert min(r[0] for r in rows) > GOAL_N - 1.0, min(r[0] for r in rows)  # no overshoot past B to speak of
    assert min(r[2] for r in rows) < -2.0, min(r[2] for r in rows)  # flown at the take-off altitude


def _journal(path: Path) -> list[dict[str, Any]]:
    """serve's JSON lines (whole lines only: serve may be writing the last one)."""
    text = path.read_text(errors="replace")
    return [json.loads(line) for line in text[: text.rfind("\n") + 1].splitlines() if line.startswith("{")]
