"""Running the daemon: the control socket first, then the vehicle, systemd told, SIGTERM obeyed.

The control socket (and its lock) comes first, so a second ``serve`` on the same config stops
before it touches the autopilot link, and ``rtdpd status`` answers while the daemon is still
connecting. SIGTERM or SIGINT is honoured at every moment — connecting, waiting for health,
during a take-off or a transport — and ends the process within about two seconds, with Hold
commanded where PX4 is still in OFFBOARD and the mission's summary written.

Under systemd the start-up timeout is short (the unit's ``TimeoutStartSec``): while the daemon
waits for PX4 it extends it by ``EXTEND_TIMEOUT_USEC`` every few seconds, so a start that still
makes progress (the loop alive, waiting for the link or the estimator) is never killed and one
that hangs is.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
from typing import Any

from rtdpd import clock
from rtdpd.config import Config
from rtdpd.io.notify import SystemdNotifier
from rtdpd.service.control import ControlServer
from rtdpd.service.daemon import Daemon
from rtdpd.service.gcs import GroundStationCommands
from rtdpd.service.process import configure_process
from rtdpd.service.status_view import headline

#: How often, and by how much, a start that is still waiting extends systemd's start timeout.
EXTEND_EVERY_S = 5.0
EXTEND_BY_S = 30.0


async def serve(cfg: Config, log: Any, stop: asyncio.Event | None = None) -> None:
    stop = stop or asyncio.Event()
    loop = asyncio.get_running_loop()
    configure_process(loop)
    for sig in (signal.SIGTERM, signal.SIGINT):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    notifier = SystemdNotifier()
    daemon = Daemon(cfg, log=log)
    gcs: GroundStationCommands | None = None
    server = ControlServer(daemon, cfg.service.socket_path, log=log)
    try:
        await server.start()
        starting = asyncio.create_task(daemon.start(), name="daemon-start")
        stopping = asyncio.create_task(stop.wait(), name="stop-signal")
        await _wait_started(notifier, daemon, starting, stopping, f"connecting to {cfg.link.url}")
        if not starting.done():
            log("service.stopping", level="warning", during=daemon.reason)
            starting.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await starting
            return
        stopping.cancel()
        starting.result()  # a refusal to start (link, health, PX4 parameters) ends serve here
        if cfg.gcs.enabled:  # mission commands from QGroundControl (MAV_CMD_USER_1..4)
            gcs = GroundStationCommands(daemon, cfg.gcs, log)
            await gcs.start()
        log("service.ready", socket=str(server.path))
        notifier.notify(READY=1, STATUS="ready: idle")
        ping = 1.0 if notifier.watchdog_interval_s is None else min(1.0, notifier.watchdog_interval_s)
        while not stop.is_set():
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), ping)
            # Only a live set-point loop earns systemd's watchdog ping.
            if clock.now() - daemon._beat_s < 2 * cfg.service.watchdog_s:
                notifier.notify(WATCHDOG=1, STATUS=_status_line(daemon))
        log("service.stopping", state=daemon.state.value)
    finally:
        notifier.notify(STOPPING=1)
        if gcs is not None:
            await gcs.close()
        await daemon.close()
        await server.close()
        notifier.close()


def _status_line(daemon: Daemon) -> str:
    """``systemctl status``'s line: the first line of ``rtdpd status`` (PX4's landing, not "idle")."""
    try:
        return headline(daemon.status())
    except Exception:  # the watchdog's ping must not depend on the status view
        return f"{daemon.state.value}: {daemon.reason}"


async def _wait_started(
    notifier: SystemdNotifier, daemon: Daemon, starting: asyncio.Task[None], stopping: asyncio.Task[bool], first: str
) -> None:
    """Wait for the start or a stop signal, telling systemd what the daemon waits for meanwhile."""
    status = first
    while True:
        notifier.notify(STATUS=status, EXTEND_TIMEOUT_USEC=int(EXTEND_BY_S * 1e6))
        done, _ = await asyncio.wait({starting, stopping}, timeout=EXTEND_EVERY_S, return_when=asyncio.FIRST_COMPLETED)
        if done:
            return
        status = daemon.reason or first
