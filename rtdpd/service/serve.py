"""Running the daemon: connect, open the control socket, tell systemd, stop on SIGTERM."""

from __future__ import annotations

import asyncio
import contextlib
import signal
import time
from typing import Any

from rtdpd.config import Config
from rtdpd.io.notify import SystemdNotifier
from rtdpd.service.control import ControlServer
from rtdpd.service.daemon import Daemon, State


async def serve(cfg: Config, log: Any, stop: asyncio.Event | None = None) -> None:
    stop = stop or asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    notifier = SystemdNotifier()
    notifier.notify(STATUS=f"connecting to {cfg.link.url}")
    daemon = Daemon(cfg, log=log)
    server = ControlServer(daemon, cfg.service.socket_path)
    try:
        await daemon.start()
        await server.start()
        log("service.ready", socket=str(server.path))
        notifier.notify(READY=1, STATUS="ready: idle")
        while not stop.is_set():
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(
                    stop.wait(), 1.0 if notifier.watchdog_interval_s is None else min(1.0, notifier.watchdog_interval_s)
                )
            # Only a live set-point loop earns systemd's watchdog ping.
            if time.monotonic() - daemon._beats["loop"] < 2 * cfg.service.watchdog_s:
                notifier.notify(WATCHDOG=1, STATUS=f"{daemon.state.value}: {daemon.reason}")
        log("service.stopping")
        notifier.notify(STOPPING=1)
        if daemon.state not in (State.IDLE, State.ABORTED):
            await daemon.abort("daemon stopping")
    finally:
        await server.close()
        await daemon.close()
        notifier.close()
