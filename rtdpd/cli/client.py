"""How the daemon's clients (mission, status, gripper) reach it: :func:`ask` is the one function
that sends a request, so a lighter transport is wired in here and nowhere else.

Nothing heavy is imported before a request is sent: ``rtdpd status`` against no daemon must
say so quickly (tests/test_cli_imports.py).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from rtdpd.config import load_config
from rtdpd.errors import DaemonRefused

#: A request or a reply on the control socket: one JSON object.
Message = dict[str, Any]


def socket_path(args: argparse.Namespace) -> str:
    """--socket, else service.socket_path of --config (the embedded one's without it)."""
    if getattr(args, "socket", None):
        return str(args.socket)
    return load_config(args.config).service.socket_path


def ask(args: argparse.Namespace, payload: Message, *, pick: str | None = None) -> Message:
    """One request, the daemon's reply returned. With --json the reply (or its ``pick`` field)
    is printed as one JSON object, a refusal as it came (ok: false); a refusal then raises
    DaemonRefused, so it still exits 1 with the daemon's reason on stderr."""
    from rtdpd.service.control import request

    reply = request(socket_path(args), payload)
    ok = bool(reply.get("ok"))
    if args.json:
        print(json.dumps(reply[pick] if ok and pick is not None else reply), flush=True)
    if not ok:
        raise DaemonRefused(f"the daemon refused: {reply.get('error')}")
    return reply
