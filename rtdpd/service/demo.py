"""``rtdpd demo``: the test vehicle, the daemon and one mission in one process tree.

The vehicle runs in a thread, the daemon on this event loop, and the mission is started
through the control socket exactly as ``rtdpd mission start`` would. The vehicle reports its
modelled battery current (PX4 SITL and the test vehicle's default report it as unknown), so
the summary holds the measured energy beside the model's prediction over the same phases.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import socket
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rtdpd import clock
from rtdpd.config import Config, replace_in
from rtdpd.errors import RtdpdError
from rtdpd.service.control import ControlServer, handle_request
from rtdpd.service.daemon import Daemon, State
from rtdpd.service.process import configure_process
from rtdpd.service.state import READY


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def run_demo(
    cfg: Config,
    lam: float,
    distance_m: float,
    log_dir: Path,
    log: Any,
    *,
    vehicle_done: Callable[[Any], None] | None = None,
    on_progress: Callable[[dict[str, Any]], None] | None = None,
    report_current: bool = True,
) -> dict[str, Any]:
    """Fly one mission; ``vehicle_done`` is handed the test vehicle (recording its track) once it
    has landed; ``on_progress`` gets the daemon's status five times a second while it flies."""
    from rtdpd.sim.vehicle import TestVehicle

    port = _free_port()
    with tempfile.TemporaryDirectory(prefix="rtdpd-demo-") as tmp:
        cfg = replace_in(cfg, "link", url=f"udpin://127.0.0.1:{port}", health_timeout_s=30.0)
        cfg = replace_in(cfg, "service", socket_path=str(Path(tmp) / "rtdpd.sock"), log_dir=str(log_dir))
        # Real time: the daemon judges telemetry (dead reckoning, staleness) on the real clock.
        vehicle = TestVehicle(
            cfg, f"127.0.0.1:{port}", warmup_s=1.0, record_track=vehicle_done is not None, report_current=report_current
        )
        vehicle.params["COM_OBL_RC_ACT"].value = 4  # Land: the daemon refuses PX4's default (hover)
        vehicle.start()
        configure_process(asyncio.get_running_loop())
        daemon = Daemon(cfg, log=log)
        server = ControlServer(daemon, cfg.service.socket_path, log=log)
        try:
            await daemon.start()
            await server.start()
            reply = await handle_request(
                daemon,
                (
                    f'{{"cmd": "mission.start", "lambda": {lam}, "goal": [{distance_m}, 0], "takeoff": true, '
                    f'"alt": {cfg.service.takeoff_altitude_m}, "land": true}}'
                ).encode(),
            )
            if not reply["ok"]:
                raise RtdpdError(f"the daemon refused the mission: {reply['error']}")
            deadline = clock.now() + 120.0 + 3.0 * distance_m
            while daemon.state not in READY and clock.now() < deadline:
                _progress(on_progress, daemon)
                await asyncio.sleep(0.2)
            if daemon.state is not State.IDLE:
                raise RtdpdError(f"the demo mission ended {daemon.state.value}: {daemon.reason}")
            deadline = clock.now() + 60.0
            while (vehicle.armed or daemon.logging_landing) and clock.now() < deadline:  # landing
                _progress(on_progress, daemon, landing=True)
                await asyncio.sleep(0.2)
            if vehicle_done is not None:
                vehicle_done(vehicle)
            summary = dict(daemon.last_summary or {})
            summary["vehicle_setpoint_gap_ms_max"] = _max_gap_ms(vehicle)
            summary["log"] = str(daemon.last_log_path) if daemon.last_log_path else None
            return summary
        finally:
            await server.close()
            await daemon.close()
            vehicle.stop()


def _progress(on_progress: Callable[[dict[str, Any]], None] | None, daemon: Daemon, landing: bool = False) -> None:
    if on_progress is None:
        return
    status = daemon.status()
    if landing:
        status["state"] = "landing"
    sample = daemon.link.sample
    if status["state"] in ("takeoff", "landing") and sample is not None:  # the mission's guard has no say here
        status["speed_mps"] = math.hypot(*sample.velocity_ned_mps[:2])
        status["height_m"] = -sample.position_ned_m[2]
    on_progress(status)


def progress_line(status: dict[str, Any]) -> str:
    """One line for a terminal: phase, distance to B, speed, ETA (blank where unknown)."""

    def num(key: str, fmt: str) -> str:
        v = status.get(key)
        return format(v, fmt) if isinstance(v, int | float) else "–"

    line = (
        f"{status.get('state', '?'):<17} {num('remaining_m', '6.1f')} m to B  {num('speed_mps', '4.1f')} m/s  "
        f"ETA {num('eta_s', '5.1f')} s"
    )
    return line + (f"  height {num('height_m', '4.1f')} m" if "height_m" in status else "")


def _max_gap_ms(vehicle: Any) -> float | None:
    t = [s.wall_s for s in vehicle.setpoints]
    return round(max((b - a) * 1000 for a, b in itertools.pairwise(t)), 2) if len(t) > 1 else None
