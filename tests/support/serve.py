"""Waiting on an ``rtdpd serve`` of another process through its control socket."""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable, Sequence
from typing import Any

from rtdpd.errors import ControlError
from rtdpd.service.control import request


def serve_status(socket_path: str, timeout_s: float = 5.0) -> dict[str, Any] | None:
    """serve's status; None while its socket is not there yet (serve is still starting Python)."""
    try:
        reply = request(socket_path, {"cmd": "status"}, timeout_s=timeout_s)
    except ControlError:
        return None
    assert reply.get("ok") is True, reply
    status: dict[str, Any] = reply["status"]
    return status


def wait_status(
    socket_path: str,
    ok: Callable[[dict[str, Any]], bool],
    what: str,
    timeout_s: float,
    procs: Sequence[subprocess.Popen[bytes]] = (),
    period_s: float = 0.1,
) -> dict[str, Any]:
    """serve's status once ``ok(status)`` holds; fails naming ``what`` after ``timeout_s`` or as soon
    as one of ``procs`` (serve, the vehicle) has ended. The period is polling, not synchronisation."""
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        ended = [f"{p.args!r} (exit {p.returncode})" for p in procs if p.poll() is not None]
        assert not ended, f"{', '.join(ended)} ended while waiting for {what}; last status: {last}"
        last = serve_status(socket_path)
        if last is not None and ok(last):
            return last
        time.sleep(period_s)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}; last status: {last}")
