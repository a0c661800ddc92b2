"""The CLI's side of the control socket: one request, one reply, blocking.

Light on purpose: `rtdpd status` and `rtdpd mission ...` import this and nothing of the daemon,
asyncio or the server, so they start in the time Python itself takes.
"""

from __future__ import annotations

import errno
import json
import socket
import time
from os import PathLike
from typing import Any

from rtdpd import clock
from rtdpd.errors import ControlError


def request(path: str | PathLike[str], payload: dict[str, Any], timeout_s: float = 10.0) -> dict[str, Any]:
    """Blocking client for the CLI: one request, one reply."""
    return exchange(path, (json.dumps(payload) + "\n").encode(), timeout_s)


def exchange(path: str | PathLike[str], line: bytes, timeout_s: float = 10.0) -> dict[str, Any]:
    """Send one request line as it is, return the reply (``request`` for JSON payloads; tests
    send hostile bytes).

    It never half-closes (``shutdown(SHUT_WR)``) its socket: the daemon takes a closed write side
    for a client that has gone and would not carry out the command.
    """
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(timeout_s)
            _connect(s, str(path), clock.now() + timeout_s)
            s.sendall(line)
            buf = b""
            while not buf.endswith(b"\n"):
                chunk = s.recv(65536)
                if not chunk:
                    break
                buf += chunk
    except FileNotFoundError as exc:
        raise ControlError(f"no daemon socket at {path}: is 'rtdpd serve' running? (service.socket_path)") from exc
    except PermissionError as exc:
        raise ControlError(f"no permission to use {path}: add yourself to the daemon's group") from exc
    except OSError as exc:
        raise ControlError(f"cannot talk to the daemon at {path}: {exc.strerror or exc}") from exc
    try:
        return dict(json.loads(buf))
    except (json.JSONDecodeError, TypeError, ValueError) as exc:
        raise ControlError(f"the daemon at {path} sent no valid reply") from exc


def _connect(s: socket.socket, path: str, deadline: float) -> None:
    while True:
        try:
            s.connect(path)
            return
        except BlockingIOError as exc:  # the daemon's listen queue is full (a flood): wait our turn
            if clock.now() > deadline:
                raise TimeoutError(errno.ETIMEDOUT, "timed out waiting for the daemon to accept") from exc
            time.sleep(0.005)
