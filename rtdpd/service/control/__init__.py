"""The control socket: newline-delimited JSON over a Unix socket, one reply line per request.

=====================  ==================================================================
:mod:`.protocol`       the wire format and its limits (line length, nesting, numbers)
:mod:`.commands`       the commands table: each command's fields and handler
:mod:`.server`         the asyncio Unix socket: permissions, connection cap, eviction
:mod:`.connection`     one client: request lines in order, idle and hang-up checks
:mod:`.lock`           one daemon per socket (``<socket>.lock``)
:mod:`.client`         the CLI's blocking ``request``: imports nothing of the daemon
=====================  ==================================================================

The request rules themselves are :mod:`rtdpd.service.request_rules` (shared with the ground
station and the CLI). Everything above is importable from here as before; only the light client
is loaded eagerly, the rest on first use, so ``rtdpd status`` does not pay for asyncio.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from rtdpd.errors import ControlError, DaemonConflict, RequestError, RtdpdError
from rtdpd.service.control.client import exchange, request

if TYPE_CHECKING:
    from rtdpd.service.control.commands import COMMANDS, Command, Hook, carry_out, handle_request
    from rtdpd.service.control.protocol import MAX_DEPTH, MAX_NUMBER_CHARS, MAX_REQUEST_BYTES, parse_request
    from rtdpd.service.control.server import ACCEPT_RETRY_S, ACCEPT_SLACK, FD_RESERVE, LISTEN_BACKLOG, ControlServer

_LAZY = {
    "COMMANDS": "commands",
    "Command": "commands",
    "Hook": "commands",
    "carry_out": "commands",
    "handle_request": "commands",
    "MAX_DEPTH": "protocol",
    "MAX_NUMBER_CHARS": "protocol",
    "MAX_REQUEST_BYTES": "protocol",
    "parse_request": "protocol",
    "ACCEPT_RETRY_S": "server",
    "ACCEPT_SLACK": "server",
    "FD_RESERVE": "server",
    "LISTEN_BACKLOG": "server",
    "ControlServer": "server",
}

__all__ = [
    "ACCEPT_RETRY_S",
    "ACCEPT_SLACK",
    "COMMANDS",
    "FD_RESERVE",
    "LISTEN_BACKLOG",
    "MAX_DEPTH",
    "MAX_NUMBER_CHARS",
    "MAX_REQUEST_BYTES",
    "Command",
    "ControlError",
    "ControlServer",
    "DaemonConflict",
    "Hook",
    "RequestError",
    "RtdpdError",
    "carry_out",
    "exchange",
    "handle_request",
    "parse_request",
    "request",
]


def __getattr__(name: str) -> object:
    """The server side, imported on first use (PEP 562)."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value
