"""The control socket: newline-delimited JSON over a Unix socket (mode 0660).

Requests are objects with a ``cmd``; every field is validated before anything happens, and
a bad request gets ``{"ok": false, "error": "..."}`` naming the field, changing nothing.

    {"cmd": "mission.start", "lambda": 0.7, "goal": [250, 0], "alt": 10, "takeoff": true,
     "release_at_goal": false, "land": false}
    {"cmd": "mission.goal", "goal": [300, 20]}      {"cmd": "mission.lambda", "lambda": 0.5}
    {"cmd": "mission.abort"}    {"cmd": "status"}    {"cmd": "gripper", "action": "release"}
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import socket
from pathlib import Path
from typing import Any

from rtdpd.errors import ControlError, RequestError
from rtdpd.io.gripper import GripperError
from rtdpd.service.daemon import Daemon, MissionRefused, MissionRequest

MAX_REQUEST_BYTES = 4096


def _number(req: dict[str, Any], key: str, lo: float, hi: float, default: float | None = None) -> float:
    if key not in req:
        if default is None:
            raise RequestError(f"'{key}' is required")
        return default
    v = req[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise RequestError(f"'{key}' must be a finite number, got {v!r}")
    if not lo <= v <= hi:
        raise RequestError(f"'{key}' must be within [{lo:g}, {hi:g}], got {v!r}")
    return float(v)


def _goal(req: dict[str, Any], daemon: Daemon | None = None) -> tuple[float, float]:
    if "goal_gps" in req:
        if "goal" in req:
            raise RequestError("give 'goal' or 'goal_gps', not both")
        gps = req["goal_gps"]
        if (
            not isinstance(gps, list)
            or len(gps) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in gps)
        ):
            raise RequestError(f"'goal_gps' must be [latitude_deg, longitude_deg], got {gps!r}")
        if not (-90.0 <= gps[0] <= 90.0 and -180.0 <= gps[1] <= 180.0):
            raise RequestError(f"'goal_gps' is not a position on Earth: {gps!r}")
        assert daemon is not None
        north, east = daemon.goal_from_gps(float(gps[0]), float(gps[1]))
        if math.hypot(north, east) > 100_000:
            raise RequestError(f"'goal_gps' is {math.hypot(north, east) / 1000:.0f} km away; at most 100 km")
        return north, east
    g = req.get("goal")
    if not isinstance(g, list) or len(g) != 2:
        raise RequestError(f"'goal' must be [north_m, east_m], got {g!r}")
    out = []
    for i, v in enumerate(g):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or abs(v) > 100_000:
            raise RequestError(f"'goal[{i}]' must be a finite number of metres (|x| <= 100 km), got {v!r}")
        out.append(float(v))
    return out[0], out[1]


def _flag(req: dict[str, Any], key: str) -> bool:
    v = req.get(key, False)
    if not isinstance(v, bool):
        raise RequestError(f"'{key}' must be true or false, got {v!r}")
    return v


_KEYS = {
    "mission.start": {"cmd", "lambda", "goal", "goal_gps", "alt", "takeoff", "release_at_goal", "land"},
    "mission.goal": {"cmd", "goal", "goal_gps"},
    "mission.lambda": {"cmd", "lambda"},
    "mission.abort": {"cmd"},
    "status": {"cmd"},
    "gripper": {"cmd", "action"},
}


async def handle_request(daemon: Daemon, raw: bytes) -> dict[str, Any]:
    try:
        req = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        return {"ok": False, "error": f"request is not JSON: {exc}"}
    if not isinstance(req, dict):
        return {"ok": False, "error": "request must be a JSON object"}
    cmd = req.get("cmd")
    if cmd not in _KEYS:
        return {"ok": False, "error": f"unknown cmd {cmd!r}; one of {', '.join(_KEYS)}"}
    unknown = set(req) - _KEYS[cmd]
    if unknown:
        return {"ok": False, "error": f"unknown field(s) for {cmd}: {', '.join(sorted(unknown))}"}
    try:
        if cmd == "status":
            return {"ok": True, "status": daemon.status()}
        if cmd == "mission.start":
            mreq = MissionRequest(
                lam=_number(req, "lambda", 0.0, 1.0, daemon.cfg.planner.default_lambda),
                goal_ne_m=_goal(req, daemon),
                altitude_m=_number(req, "alt", 1.0, 500.0, daemon.cfg.service.takeoff_altitude_m),
                takeoff=_flag(req, "takeoff"),
                release_at_goal=_flag(req, "release_at_goal"),
                land=_flag(req, "land"),
            )
            daemon.start_mission(mreq)
            return {"ok": True, "state": daemon.state.value}
        if cmd == "mission.goal":
            daemon.set_goal(_goal(req, daemon))
            return {"ok": True}
        if cmd == "mission.lambda":
            daemon.set_lambda(_number(req, "lambda", 0.0, 1.0))
            return {"ok": True}
        if cmd == "mission.abort":
            await daemon.abort("abort requested over the control socket")
            return {"ok": True, "state": daemon.state.value}
        action = req.get("action")
        if action not in ("grab", "release", "status"):
            raise RequestError(f"'action' must be grab, release or status, got {action!r}")
        return {"ok": True, **(await daemon.gripper_command(action))}
    except (RequestError, MissionRefused, GripperError, ValueError) as exc:
        return {"ok": False, "error": str(exc)}


class ControlServer:
    def __init__(self, daemon: Daemon, path: str | Path) -> None:
        self.daemon = daemon
        self.path = Path(path)
        self._server: asyncio.base_events.Server | None = None

    async def start(self) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()
            self._server = await asyncio.start_unix_server(self._serve, path=str(self.path), limit=MAX_REQUEST_BYTES)
            os.chmod(self.path, 0o660)
        except OSError as exc:
            raise ControlError(
                f"cannot create the control socket {self.path}: {exc.strerror or exc} (service.socket_path)"
            ) from None

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            while True:
                try:
                    line = await reader.readline()
                except (ValueError, asyncio.LimitOverrunError):
                    writer.write(b'{"ok": false, "error": "request longer than 4096 bytes"}\n')
                    break
                if not line:
                    break
                reply = await handle_request(self.daemon, line)
                writer.write((json.dumps(reply) + "\n").encode())
                await writer.drain()
        except (ConnectionError, OSError):
            pass
        finally:
            writer.close()

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()


def request(path: str | Path, payload: dict[str, Any], timeout_s: float = 10.0) -> dict[str, Any]:
    """Blocking client for the CLI: one request, one reply."""
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(timeout_s)
            s.connect(str(path))
            s.sendall((json.dumps(payload) + "\n").encode())
            buf = b""
            while not buf.endswith(b"\n"):
                chunk = s.recv(65536)
                if not chunk:
                    break
                buf += chunk
    except FileNotFoundError:
        raise ControlError(f"no daemon socket at {path}: is 'rtdpd serve' running? (service.socket_path)") from None
    except PermissionError:
        raise ControlError(f"no permission to use {path}: add yourself to the daemon's group") from None
    except OSError as exc:
        raise ControlError(f"cannot talk to the daemon at {path}: {exc.strerror or exc}") from None
    try:
        return dict(json.loads(buf))
    except (json.JSONDecodeError, TypeError):
        raise ControlError(f"the daemon at {path} sent no valid reply") from None
