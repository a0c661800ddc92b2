"""The daemon end to end: the test vehicle, the CLI over the control socket — through the real
MAVSDK on loopback in real time (``e2e``: one whole transport, which a virtual twin must match,
the start-up refusals, serve under systemd), or through the virtual link in simulated time.
Faults live in test_faults.py; these are the flights that should go well."""

from __future__ import annotations

import asyncio
import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml
from fault_scenarios import Bench, bench_config, write_config
from support import free_udp_port, until
from support.bench import simulated_time

from rtdpd.config import replace_in
from rtdpd.errors import LinkError, UnsafeVehicleConfig
from rtdpd.io.flightlog import read_flight_log
from rtdpd.physics.geo import GeoReference
from rtdpd.service.daemon import Daemon, State
from rtdpd.sim import simulate_transport
from rtdpd.sim.vehicle import Mode, TestVehicle
from rtdpd.sim.vehicle.track import transport_figures
from rtdpd.sim.virtual_time import run_virtual

PREFIX = re.compile(r"^<([0-7])>(\{.*\})$")
LEG_M = 60.0  # the whole transport's leg: accelerate, cruise, brake and arrive, as 250 m shows
GOAL = f"{LEG_M:.0f},0"


async def cli(b: Bench, command: str, *args: str) -> int:
    """``rtdpd COMMAND --socket S ARGS...`` in a thread, as a pilot's terminal would run it."""
    return await b.cli(command, *args)


async def _whole_transport(tmp: Path) -> tuple[dict[str, Any], float]:
    """60 m at λ 0.7 with a 6 m take-off (--alt over the configured 10 m), started by the CLI:
    (summary, seconds on the loop's clock)."""
    loop = asyncio.get_running_loop()
    async with Bench(tmp, overrides={"service": {"takeoff_altitude_m": 10.0}}) as b:
        t0 = loop.time()
        assert await cli(b, "mission", "start", "--lambda", "0.7", "--goal", GOAL, "--takeoff", "--alt", "6") == 0
        await until(lambda: not b.daemon.sm.active, 160.0, "the mission to end")
        return dict(b.daemon.last_summary or {}), loop.time() - t0


def _kinds(value: Any) -> Any:
    """A summary's shape: its keys and the type of each value (None, numbers alike)."""
    if isinstance(value, dict):
        return {k: _kinds(v) for k, v in value.items() if k != "log_path"}
    if isinstance(value, list):
        return [_kinds(v) for v in value]
    return "number" if isinstance(value, (int, float)) and not isinstance(value, bool) else type(value).__name__


@pytest.mark.e2e
async def test_whole_transport_through_the_cli_matches_simulate(tmp_path: Path) -> None:
    async with Bench(tmp_path, overrides={"service": {"takeoff_altitude_m": 10.0}}) as b:
        assert await cli(b, "mission", "start", "--lambda", "0.7", "--goal", GOAL, "--takeoff", "--alt", "6") == 0
        await until(lambda: b.daemon.state is State.TRANSPORT, 40.0, "the transport")
        await until(lambda: not b.daemon.sm.active, 120.0, "the mission to end")
        assert b.daemon.state is State.IDLE, b.daemon.reason
        summary = b.daemon.last_summary
        assert summary is not None and summary["arrived"] and summary["outcome"] == "arrived"
        n, e, d = b.vehicle.position_ned
        assert abs(n - LEG_M) < 0.5 and abs(e) < 0.5 and b.vehicle.mode is Mode.HOLD
        assert abs(-d - 6.0) < 1.0, d  # --alt 6, not service.takeoff_altitude_m
        # The arrival, from the vehicle's own track (simulated time): PX4's modelled loops, led.
        fig = transport_figures(b.vehicle.track, (LEG_M, 0.0))
        assert fig["overshoot_m"] <= 0.5 and fig["settle_s"] <= 3.0
        # The same settings in the simulator (PX4's control, as the test vehicle flies).
        sim = simulate_transport(b.cfg, 0.7, LEG_M)
        assert fig["transport_s"] <= 1.1 * sim.time_s
        assert summary["energy_source"] == "measured"
        assert summary["energy_measured_j"] == pytest.approx(sim.energy_j, rel=0.08)
        # The model over the same ticks and phases as the measurement: like for like.
        assert summary["energy_predicted_j"] == pytest.approx(summary["energy_measured_j"], rel=0.10)
        # Gap figures are the benchmark's (tools/bench_daemon.py); here: the daemon counted
        # its own sends at about the configured rate.
        assert summary["setpoints"]["sends"] > 20.0 * summary["time_s"] * 0.9
        log = read_flight_log(b.daemon.last_log_path)
        assert len(log["t_s"]) > 100 and any(isinstance(e, str) and e.startswith("replan") for e in log["event"])
        assert any(p is not None for p in log["battery_pct"])
        assert min(log["t_s"]) >= 0 and log["phase"][0] == "takeoff" and f"goal {LEG_M:.0f} N 0 E" in log["event"][0]
        assert log["predicted_energy_j"][-1] == pytest.approx(summary["energy_predicted_j"], rel=0.01)
        assert all(isinstance(u, str) and u.endswith("Z") for u in log["utc"])
        boot = [a for a in log["autopilot_time_s"] if a is not None]  # the vehicle's sim clock, real time here
        assert len(boot) > 0.9 * len(log["t_s"]) and boot == sorted(boot)
        assert b.log.tracebacks == 0
    # The same mission through the virtual link in simulated time (on a thread of its own: its
    # loop is not this one) reports the same fields, and flies the same transport within 3 %.
    virtual, _ = await asyncio.to_thread(run_virtual, _whole_transport(tmp_path / "virtual"), start_s=1000.0)
    assert _kinds(virtual) == _kinds(summary)
    assert virtual["time_s"] == pytest.approx(summary["time_s"], rel=0.03)
    assert virtual["energy_measured_j"] == pytest.approx(summary["energy_measured_j"], rel=0.03)


@simulated_time
async def test_landing_is_logged_until_the_vehicle_is_down(tmp_path: Path) -> None:
    async with Bench(tmp_path) as b:
        assert await cli(b, "mission", "start", "--lambda", "0.5", "--goal", "20,0", "--takeoff", "--land") == 0
        await until(lambda: not b.daemon.sm.active, 90.0, "the mission to end")
        assert b.daemon.state is State.IDLE, b.daemon.reason
        await until(lambda: not b.daemon.logging_landing, 90.0, "the landing's log")
        summary_file = json.loads(Path(b.daemon.last_log_path).with_suffix(".json").read_text())
        assert summary_file["landed_s"] > summary_file["mission_s"]
        log = read_flight_log(b.daemon.last_log_path)
        landing = [i for i, p in enumerate(log["phase"]) if p == "landing"]
        assert landing and landing[-1] == len(log["phase"]) - 1 and str(log["event"][-1]).startswith("landed")
        assert log["down_m"][landing[-1]] > log["down_m"][landing[0]] + 5.0  # it came down, and was logged doing so
        assert log["t_s"] == sorted(log["t_s"])


@simulated_time
async def test_goal_change_abort_and_refusals(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    async with Bench(tmp_path) as b:
        assert await cli(b, "mission", "start", "--lambda", "0.2", "--goal", "80,0", "--takeoff") == 0
        await until(lambda: b.daemon.state in (State.TRANSPORT, State.FINAL), 40.0, "the transport")
        # A second start while one runs is refused and changes nothing.
        assert await cli(b, "mission", "start", "--lambda", "0.5", "--goal", "10,0") == 1
        assert "already running" in capsys.readouterr().err
        assert await cli(b, "mission", "lambda", "1.5") == 2
        assert await cli(b, "mission", "start", "--lambda", "0.5", "--goal", "9000,0") == 1
        home = b.vehicle.home_ref
        lat, lon, _ = GeoReference(home.lat_deg, home.lon_deg, 0.0).to_global(30.0, 20.0, 0.0)
        assert await cli(b, "mission", "goal", "--gps", f"{lat},{lon}") == 0
        await until(lambda: b.vehicle.velocity_ned[1] > 0.3, 10.0, "the vehicle to turn east")
        m = b.daemon.mission
        assert m is not None and m.goal_rel == pytest.approx((30.0, 20.0), abs=0.5)
        assert await cli(b, "mission", "abort") == 0
        assert b.daemon.state is State.ABORTED
        await until(lambda: b.vehicle.mode is Mode.HOLD, 5.0, "PX4 Hold")
        assert await cli(b, "status", "--json") == 0
        out = capsys.readouterr().out
        assert '"state": "aborted"' in out and '"battery_pct"' in out
        summary = b.daemon.last_summary
        assert summary is not None and summary["outcome"].startswith("aborted")
    pytest.importorskip("matplotlib")
    from rtdpd.plots import plot_flight_log

    fig = plot_flight_log(read_flight_log(b.daemon.last_log_path), tmp_path / "moved.png")
    labels = {t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()}
    assert {"A (start)", "B, first goal", "B, moved", "goal changed"} <= labels


@pytest.mark.e2e
async def test_refusals_at_start_name_what_to_fix(tmp_path: Path) -> None:
    port = free_udp_port()
    cfg = replace_in(bench_config(tmp_path, port), "link", health_timeout_s=1.0)
    with TestVehicle(cfg, f"127.0.0.1:{port}", warmup_s=60.0):
        daemon = Daemon(cfg)
        with pytest.raises(LinkError, match="local position, global position, home position, armable not OK"):
            await daemon.start()
        await daemon.close()
    port = free_udp_port()
    cfg = bench_config(tmp_path, port)
    with TestVehicle(cfg, f"127.0.0.1:{port}", warmup_s=0.3):  # PX4's default COM_OBL_RC_ACT = 0
        daemon = Daemon(cfg)
        with pytest.raises(
            UnsafeVehicleConfig,
            match=r"COM_OBL_RC_ACT is 0 \(Position\).*one of 3 \(Return\), 4 \(Land\).*"
            r"`param set COM_OBL_RC_ACT 4` in PX4's shell, `rtdpd sim-vehicle --param COM_OBL_RC_ACT=4`",
        ):
            await daemon.start()
        await daemon.close()


@pytest.mark.e2e
async def test_serve_tells_systemd_and_stops_on_sigterm(tmp_path: Path) -> None:
    import socket as _socket

    port = free_udp_port()
    cfg = bench_config(tmp_path, port)
    config_file = write_config(tmp_path, cfg)
    notify_path = tmp_path / "notify.sock"
    with (
        TestVehicle(cfg, f"127.0.0.1:{port}", warmup_s=0.3) as vehicle,
        _socket.socket(_socket.AF_UNIX, _socket.SOCK_DGRAM) as sd,
    ):
        vehicle.params["COM_OBL_RC_ACT"].value = 4
        sd.bind(str(notify_path))
        sd.settimeout(20.0)
        data = yaml.safe_load(config_file.read_text())
        data["link"]["mavsdk_log_level"] = "info"  # MAVSDK's own lines too: they must come through as ours
        config_file.write_text(yaml.safe_dump(data))
        err_path = tmp_path / "stderr"
        err = open(err_path, "wb")  # noqa: SIM115  (the child writes it; closed in finally)
        st = os.fstat(err.fileno())
        env = {
            **os.environ,
            "NOTIFY_SOCKET": str(notify_path),
            "WATCHDOG_USEC": "1000000",
            "JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}",  # stderr is "the journal", as under systemd
        }
        proc = subprocess.Popen(
            [sys.executable, "-m", "rtdpd", "serve", "--config", str(config_file)], env=env, stderr=err
        )
        try:
            seen = ""
            while "READY=1" not in seen or "WATCHDOG=1" not in seen:
                seen += (await asyncio.to_thread(sd.recv, 4096)).decode() + "\n"
            assert "STATUS=connecting to" in seen
            assert "STATUS=idle: ready" in seen.split("WATCHDOG=1", 1)[1]  # the watchdog's status: rtdpd status's line
            # The short TimeoutStartSec is extended while PX4 is awaited, before READY.
            assert "EXTEND_TIMEOUT_USEC=30000000" in seen.split("READY=1")[0]
            from rtdpd.service.control import request

            sock = str(yaml.safe_load(config_file.read_text())["service"]["socket_path"])
            refused = await asyncio.to_thread(request, sock, {"cmd": "mission.start", "lambda": 0.5, "goal": [9e9, 0]})
            assert refused["ok"] is False
            proc.send_signal(signal.SIGTERM)
            while "STOPPING=1" not in seen:
                seen += (await asyncio.to_thread(sd.recv, 4096)).decode() + "\n"
            assert await asyncio.to_thread(proc.wait, 20) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
            err.close()
    # Every line on stderr is journald's priority prefix and one JSON object, MAVSDK's included.
    lines = err_path.read_text().splitlines()
    events = []
    for line in lines:
        m = re.match(r"^<([0-7])>(\{.*\})$", line)
        assert m is not None, f"not a journal JSON line: {line!r}"
        events.append(json.loads(m.group(2)))
    assert any(e["event"] == "mavsdk" and e["message"] for e in events)
    assert any(e["event"] == "service.ready" for e in events)
    # The refused mission reaches `journalctl -p warning` (priority 4).
    refusals = [(int(m.group(1)), json.loads(m.group(2))) for m in map(PREFIX.match, lines) if m]
    assert any(p <= 4 and e["event"] == "control.refused" and e["cmd"] == "mission.start" for p, e in refusals)
