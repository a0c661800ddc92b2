"""The daemon end to end: the real MAVSDK, the test vehicle on loopback, the CLI over the
control socket."""

from __future__ import annotations

import asyncio
import dataclasses
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from vehicle_flows import free_udp_port

from rtdpd.cli import main
from rtdpd.config import Config, replace_in
from rtdpd.io.flightlog import read_flight_log
from rtdpd.service.control import ControlServer
from rtdpd.service.daemon import Daemon, MissionRequest, State
from rtdpd.sim import simulate_transport
from rtdpd.sim.vehicle import Mode, TestVehicle


class EventLog:
    """The daemon's log(event, level, **fields) calls, kept for assertions; warnings and
    errors also go to stderr, where pytest shows them for a failing test."""

    def __init__(self) -> None:
        self.events: list[tuple[str, str, dict[str, Any]]] = []

    def __call__(self, event: str, level: str = "info", **fields: Any) -> None:
        self.events.append((event, level, fields))
        if level in ("warning", "error", "critical"):
            print(f"[{level}] {event} {fields}", file=sys.stderr)

    def named(self, event: str) -> list[dict[str, Any]]:
        return [f for e, _, f in self.events if e == event]


@dataclasses.dataclass
class Rig:
    cfg: Config
    vehicle: TestVehicle
    daemon: Daemon
    socket: str
    log_dir: Path

    async def cli(self, command: str, *args: str) -> int:
        """``rtdpd COMMAND --socket S ARGS...`` in a thread, as a pilot's terminal would run it."""
        return await asyncio.to_thread(main, [command, "--socket", self.socket, *args])

    async def wait_state(self, states: tuple[State, ...], timeout_s: float) -> float:
        t0 = time.monotonic()
        while self.daemon.state not in states:
            if time.monotonic() - t0 > timeout_s:
                raise AssertionError(
                    f"daemon stayed {self.daemon.state.value} ({self.daemon.reason}) for {timeout_s} s"
                )
            await asyncio.sleep(0.05)
        return time.monotonic() - t0


def write_config(tmp_path: Path, cfg: Config) -> Path:
    """The YAML a separate ``rtdpd serve`` process reads for this rig."""
    path = tmp_path / "rtdpd.yaml"
    link = {"url": cfg.link.url, "health_timeout_s": cfg.link.health_timeout_s}
    service = {"socket_path": cfg.service.socket_path, "log_dir": cfg.service.log_dir}
    path.write_text(yaml.safe_dump({"link": link, "service": service}))
    return path


def rig_config(tmp_path: Path, port: int) -> Config:
    cfg = replace_in(Config(), "link", url=f"udpin://127.0.0.1:{port}", health_timeout_s=20.0, connect_timeout_s=10.0)
    return replace_in(cfg, "service", socket_path=str(tmp_path / "rtdpd.sock"), log_dir=str(tmp_path / "flights"))


@pytest.fixture
async def rig(tmp_path: Path, request: pytest.FixtureRequest) -> AsyncIterator[Rig]:
    port = free_udp_port()
    cfg = rig_config(tmp_path, port)
    vehicle = TestVehicle(cfg, f"127.0.0.1:{port}", warmup_s=0.5, report_current=True)
    vehicle.params["COM_OBL_RC_ACT"].value = 4
    vehicle.start()
    plan_factory = getattr(request, "param", None)
    daemon = Daemon(cfg, log=EventLog(), plan_fn=plan_factory() if plan_factory else None)
    server = ControlServer(daemon, cfg.service.socket_path)
    await daemon.start()
    await server.start()
    try:
        yield Rig(cfg, vehicle, daemon, cfg.service.socket_path, tmp_path / "flights")
    finally:
        await server.close()
        await daemon.close()
        vehicle.stop()


async def test_whole_transport_through_the_cli_matches_simulate(rig: Rig) -> None:
    assert await rig.cli("mission", "start", "--lambda", "0.7", "--goal", "250,0", "--takeoff", "--alt", "10") == 0
    await rig.wait_state((State.TRANSPORT,), 40.0)
    await rig.wait_state((State.IDLE, State.ABORTED), 120.0)
    assert rig.daemon.state is State.IDLE, rig.daemon.reason
    summary = rig.daemon.last_summary
    assert summary is not None and summary["arrived"]
    n, e, _ = rig.vehicle.position_ned
    assert abs(n - 250.0) < 0.5 and abs(e) < 0.5 and rig.vehicle.mode is Mode.HOLD
    # The same settings in the simulator, with PX4's set-point shaping the test vehicle applies.
    sim = simulate_transport(replace_in(rig.cfg, "sim", px4_setpoint_shaping=True), 0.7, 250.0)
    assert summary["energy_source"] == "measured"
    assert summary["time_s"] == pytest.approx(sim.time_s, rel=0.05)
    assert summary["energy_measured_j"] == pytest.approx(sim.energy_j, rel=0.05)
    # Set-point gap figures are the benchmark's (tools/bench_daemon.py), not a timed assertion
    # here; the test checks that the daemon counted its own sends at the configured rate.
    sends = summary["setpoints"]
    assert sends["sends"] > 20.0 * summary["time_s"] * 0.9
    log = read_flight_log(rig.daemon.last_log_path)
    assert len(log["t_s"]) > 100 and any(isinstance(e, str) and e.startswith("replan") for e in log["event"])


async def test_goal_change_abort_and_refusals(rig: Rig, capsys: pytest.CaptureFixture[str]) -> None:
    assert await rig.cli("mission", "start", "--lambda", "0.2", "--goal", "80,0", "--takeoff") == 0
    await rig.wait_state((State.TRANSPORT, State.FINAL), 40.0)
    # A second start while one runs is refused and changes nothing.
    assert await rig.cli("mission", "start", "--lambda", "0.5", "--goal", "10,0") == 1
    assert "already running" in capsys.readouterr().err
    assert await rig.cli("mission", "lambda", "1.5") == 2
    from rtdpd.physics.geo import GeoReference

    lat, lon, _ = GeoReference(rig.vehicle.home_ref.lat_deg, rig.vehicle.home_ref.lon_deg, 0.0).to_global(
        30.0, 20.0, 0.0
    )
    assert await rig.cli("mission", "goal", "--gps", f"{lat},{lon}") == 0
    await asyncio.sleep(4.0)
    m = rig.daemon.mission
    assert m is not None and m.goal_rel == pytest.approx((30.0, 20.0), abs=0.5)
    ve = rig.vehicle.velocity_ned[1]
    assert ve > 0.3  # heading east now
    assert await rig.cli("mission", "abort") == 0
    assert rig.daemon.state is State.ABORTED
    await asyncio.sleep(1.5)
    assert rig.vehicle.mode is Mode.HOLD
    assert await rig.cli("status", "--json") == 0
    assert '"state": "aborted"' in capsys.readouterr().out


_RELEASE_HUNG_PLANNER = threading.Event()


def _hang_after(calls: int) -> Any:
    def factory() -> Any:
        planner_calls = {"n": 0}
        real: dict[str, Any] = {}

        def plan(v0: float, remaining: float, lam: float, env: Any) -> Any:
            planner_calls["n"] += 1
            if planner_calls["n"] > calls:
                _RELEASE_HUNG_PLANNER.wait(20.0)  # a planner that hangs (released at teardown)
            if "planner" not in real:
                from rtdpd.planner import Planner

                real["planner"] = Planner.from_config(Config())
            return real["planner"].replan(v0, remaining, lam, env)

        return plan

    return factory


@pytest.mark.parametrize("rig", [_hang_after(15)], indirect=True)
async def test_watchdog_holds_when_the_planner_hangs(rig: Rig) -> None:
    rig.daemon.start_mission(MissionRequest(0.5, (60.0, 0.0), 10.0, takeoff=True))
    await rig.wait_state((State.TRANSPORT, State.FINAL), 40.0)
    t0 = time.monotonic()
    while rig.vehicle.mode is Mode.OFFBOARD:
        assert time.monotonic() - t0 < 30.0, "the vehicle never left OFFBOARD"
        await asyncio.sleep(0.01)
    hang_seen = rig.daemon._busy_since  # still stuck in the planner
    try:
        assert rig.vehicle.mode is Mode.HOLD and "planner stalled" in rig.daemon.reason
        assert hang_seen is not None
        assert time.monotonic() - hang_seen <= rig.cfg.service.watchdog_s + 0.5
    finally:
        _RELEASE_HUNG_PLANNER.set()


async def test_sigkill_leaves_the_vehicle_to_px4_and_a_readable_log(tmp_path: Path) -> None:
    port = free_udp_port()
    cfg = rig_config(tmp_path, port)
    config_file = write_config(tmp_path, cfg)
    vehicle = TestVehicle(cfg, f"127.0.0.1:{port}", warmup_s=0.5)
    vehicle.params["COM_OBL_RC_ACT"].value = 4  # Land
    vehicle.start()
    proc = subprocess.Popen(
        [sys.executable, "-m", "rtdpd", "serve", "--config", str(config_file)], stderr=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 30.0
        while not Path(cfg.service.socket_path).exists():
            assert time.monotonic() < deadline and proc.poll() is None, "the daemon did not come up"
            await asyncio.sleep(0.1)
        code = await asyncio.to_thread(
            main,
            [
                "mission",
                "--socket",
                cfg.service.socket_path,
                "start",
                "--lambda",
                "0.5",
                "--goal",
                "100,0",
                "--takeoff",
            ],
        )
        assert code == 0
        deadline = time.monotonic() + 40.0
        while not (vehicle.mode is Mode.OFFBOARD and vehicle.position_ned[0] > 10.0):
            assert time.monotonic() < deadline, "the transport did not start"
            await asyncio.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        killed = time.monotonic()
        while vehicle.mode is Mode.OFFBOARD:
            assert time.monotonic() - killed < 3.0, "PX4's offboard-loss action did not come"
            await asyncio.sleep(0.01)
        assert vehicle.mode is Mode.LAND
        logs = list(Path(cfg.service.log_dir).glob("*.csv"))
        assert len(logs) == 1
        cols = read_flight_log(logs[0])
        assert len(cols["t_s"]) > 10 and max(v for v in cols["north_m"] if v is not None) > 5.0
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
        vehicle.stop()


async def test_refusals_at_start_name_what_to_fix(tmp_path: Path) -> None:
    from rtdpd.io.link import LinkError, UnsafeVehicleConfig

    port = free_udp_port()
    cfg = replace_in(rig_config(tmp_path, port), "link", health_timeout_s=1.0)
    with TestVehicle(cfg, f"127.0.0.1:{port}", warmup_s=60.0):
        daemon = Daemon(cfg)
        with pytest.raises(LinkError, match="local position, global position, home position, armable not OK"):
            await daemon.start()
        await daemon.close()
    port = free_udp_port()
    cfg = rig_config(tmp_path, port)
    with TestVehicle(cfg, f"127.0.0.1:{port}", warmup_s=0.3):  # PX4's default COM_OBL_RC_ACT = 0
        daemon = Daemon(cfg)
        with pytest.raises(
            UnsafeVehicleConfig, match=r"COM_OBL_RC_ACT is 0 \(Position\).*one of 3 \(Return\), 4 \(Land\)"
        ):
            await daemon.start()
        await daemon.close()


async def test_link_drop_ends_in_hold_and_never_resumes_old_setpoints(rig: Rig) -> None:
    assert await rig.cli("mission", "start", "--lambda", "0.5", "--goal", "120,0", "--takeoff") == 0
    await rig.wait_state((State.TRANSPORT,), 40.0)
    await asyncio.sleep(2.0)
    rig.vehicle.drop_link(3.0)
    await asyncio.sleep(3.5)  # link back
    t_back = time.monotonic()
    while time.monotonic() - t_back < 4.0:
        await asyncio.sleep(0.1)
    assert rig.daemon.state is State.ABORTED
    assert rig.vehicle.mode is Mode.HOLD
    offboard_after = [w for w, m, _ in rig.vehicle.mode_log if m is Mode.OFFBOARD and w > t_back + 1.0]
    assert not offboard_after
    assert abs(rig.vehicle.velocity_ned[0]) < 1.0  # holding, not flying a stale set-point


async def test_serve_tells_systemd_and_stops_on_sigterm(tmp_path: Path) -> None:
    import socket as _socket

    port = free_udp_port()
    cfg = rig_config(tmp_path, port)
    config_file = write_config(tmp_path, cfg)
    notify_path = tmp_path / "notify.sock"
    with (
        TestVehicle(cfg, f"127.0.0.1:{port}", warmup_s=0.3) as vehicle,
        _socket.socket(_socket.AF_UNIX, _socket.SOCK_DGRAM) as sd,
    ):
        vehicle.params["COM_OBL_RC_ACT"].value = 4
        sd.bind(str(notify_path))
        sd.settimeout(20.0)
        env = {**os.environ, "NOTIFY_SOCKET": str(notify_path), "WATCHDOG_USEC": "1000000"}
        proc = subprocess.Popen(
            [sys.executable, "-m", "rtdpd", "serve", "--config", str(config_file)], env=env, stderr=subprocess.DEVNULL
        )
        try:
            seen = ""
            while "READY=1" not in seen or "WATCHDOG=1" not in seen:
                seen += (await asyncio.to_thread(sd.recv, 4096)).decode() + "\n"
            proc.send_signal(signal.SIGTERM)
            while "STOPPING=1" not in seen:
                seen += (await asyncio.to_thread(sd.recv, 4096)).decode() + "\n"
            assert await asyncio.to_thread(proc.wait, 20) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
