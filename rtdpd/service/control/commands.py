"""The control commands: one table entry per command, its request fields and its handler.

    {"cmd": "mission.start", "lambda": 0.7, "goal": [250, 0], "alt": 10, "takeoff": true,
     "release_at_goal": false, "land": false, "return": false, "lambda_return": 0.9}
    {"cmd": "mission.goal", "goal": [300, 20]}      {"cmd": "mission.lambda", "lambda": 0.5}
    {"cmd": "mission.abort"}    {"cmd": "status"}    {"cmd": "gripper", "action": "release"}

A request is checked whole before anything happens (its ``cmd``, no field another command's, each
field through :mod:`rtdpd.service.request_rules`); a bad one gets ``{"ok": false, "error": ...}``
naming the field and changes nothing. The control socket (:func:`handle_request`) and the ground
station (:func:`carry_out`, with its own :class:`~rtdpd.service.request_rules.Names`) both come here.

A command that changes something is not carried out once its client has gone (it gave up waiting,
so nobody would see the result); ``mission.abort`` always is. An unexpected exception is one reply
and one log line, never a traceback per request.
"""

from __future__ import annotations

import logging
import traceback
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rtdpd.errors import ClientGone, RequestError, RtdpdError
from rtdpd.logtypes import Log
from rtdpd.service import request_rules as rules
from rtdpd.service.control.protocol import Reply, parse_request
from rtdpd.service.request_rules import SOCKET, Names, show

if TYPE_CHECKING:
    from rtdpd.service.daemon import Daemon

Hook = Callable[[str], Awaitable[None]]

_stdlib_log = logging.getLogger("rtdpd.control")


def default_log(event: str, **fields: Any) -> None:
    """Fallback when no ``log`` is given: one stdlib line, so internal errors are never silent."""
    fields.pop("traceback", None)
    _stdlib_log.warning("%s %s", event, " ".join(f"{k}={v!r}" for k, v in fields.items()))


@dataclass(frozen=True)
class Call:
    """One checked request on its way to the daemon."""

    daemon: Daemon
    req: Mapping[str, object]
    names: Names
    origin: str
    ready: Callable[[bool], Awaitable[None]]  # ready(changes): the last moment to pause or drop it


Handler = Callable[[Call], Awaitable[Reply]]


@dataclass(frozen=True)
class Command:
    """A control command: its name (``cmd``), the fields its request may hold, its handler."""

    name: str
    fields: frozenset[str]
    run: Handler


async def _status(c: Call) -> Reply:
    await c.ready(False)
    return {"ok": True, "status": c.daemon.status()}


async def _start(c: Call) -> Reply:
    d = c.daemon
    mreq = rules.mission_request(c.req, rules.Limits.from_config(d.cfg), c.names, d.goal_from_gps)
    await c.ready(True)
    await d.check_battery(mreq)  # refuses, with both numbers, a mission the battery cannot fly
    d.start_mission(mreq)
    return {"ok": True, "state": d.state.value}


async def _goal(c: Call) -> Reply:
    goal = rules.goal(c.req, c.names, c.daemon.goal_from_gps)
    await c.ready(True)
    c.daemon.set_goal(goal)
    return {"ok": True}


async def _lambda(c: Call) -> Reply:
    lam = rules.LAMBDA.get(c.req, c.names)
    await c.ready(True)
    c.daemon.set_lambda(lam)
    return {"ok": True}


async def _abort(c: Call) -> Reply:
    await c.ready(False)  # an abort is carried out even for a client that has gone
    said = await c.daemon.abort(f"abort requested over {c.origin}")
    return {"ok": True, "state": c.daemon.state.value, **({"result": said} if isinstance(said, str) else {})}


async def _gripper(c: Call) -> Reply:
    action = rules.gripper_action(c.req, c.names)
    force = rules.flag(c.req, "force", c.names)  # a release in flight drops the payload: refused without it
    await c.ready(action != "status")
    return {"ok": True, **(await c.daemon.gripper_command(action, force=force))}


_START_FIELDS = ("lambda", "goal", "goal_gps", "alt", "takeoff", "release_at_goal", "land", "return", "lambda_return")

#: Every command the socket takes, in the order its errors list them.
COMMANDS: dict[str, Command] = {
    c.name: c
    for c in (
        Command("mission.start", frozenset(_START_FIELDS), _start),
        Command("mission.goal", frozenset(("goal", "goal_gps")), _goal),
        Command("mission.lambda", frozenset(("lambda",)), _lambda),
        Command("mission.abort", frozenset(), _abort),
        Command("status", frozenset(), _status),
        Command("gripper", frozenset(("action", "force")), _gripper),
    )
}


def command_of(req: Mapping[str, object]) -> Command:
    """The request's command, its ``cmd`` checked and its fields checked against that command's."""
    if "cmd" not in req:
        raise RequestError(f"'cmd' is required; one of {', '.join(COMMANDS)}")
    cmd = req["cmd"]
    if not isinstance(cmd, str):
        raise RequestError(f"'cmd' must be a string, one of {', '.join(COMMANDS)}; got {show(cmd)}")
    command = COMMANDS.get(cmd)
    if command is None:
        raise RequestError(f"unknown cmd {show(cmd)}; one of {', '.join(COMMANDS)}")
    unknown = sorted(set(req) - command.fields - {"cmd"})
    if unknown:
        names = ", ".join(k if len(k) <= 40 else k[:37] + "..." for k in unknown[:10])
        more = f" and {len(unknown) - 10} more" if len(unknown) > 10 else ""
        raise RequestError(f"unknown field(s) for {cmd}: {names}{more}")
    return command


@dataclass(frozen=True)
class _Asker:
    """Who asks and what they want to hear (see :func:`handle_request`)."""

    log: Log
    names: Names = SOCKET
    origin: str = "the control socket"
    client_alive: Callable[[], bool] | None = None
    before_execute: Hook | None = None
    on_error: Callable[[BaseException], None] | None = None


async def handle_request(
    daemon: Daemon,
    raw: bytes,
    *,
    log: Log | None = None,
    client_alive: Callable[[], bool] | None = None,
    before_execute: Hook | None = None,
    origin: str = "the control socket",
    on_error: Callable[[BaseException], None] | None = None,
) -> Reply:
    """Validate and carry out one request line; never raises, always returns a reply.

    ``origin`` names who asked in an abort's reason; ``on_error(exc)`` hears the exception behind
    a refusal. ``client_alive`` is asked right before a command that changes something; when it
    says the client has gone the command is skipped and logged (``mission.abort`` runs regardless).
    ``before_execute(cmd)`` runs between validation and execution (tests pause there).
    """
    asker = _Asker(log or default_log, SOCKET, origin, client_alive, before_execute, on_error)
    return await _answer(daemon, lambda: parse_request(raw), asker)


async def carry_out(
    daemon: Daemon,
    req: Mapping[str, object],
    *,
    names: Names,
    log: Log | None = None,
    origin: str,
    on_error: Callable[[BaseException], None] | None = None,
) -> Reply:
    """:func:`handle_request` for a request already decoded (the ground station's), its refusals
    naming the fields as ``names`` call them."""
    asker = _Asker(log or default_log, names, origin, on_error=on_error)
    return await _answer(daemon, lambda: dict(req), asker)


async def _answer(daemon: Daemon, decode: Callable[[], Mapping[str, object]], asker: _Asker) -> Reply:
    cmd = "?"

    async def ready(changes: bool) -> None:
        if asker.before_execute is not None:
            await asker.before_execute(cmd)
        if changes and asker.client_alive is not None and not asker.client_alive():
            raise ClientGone

    try:
        req = decode()
        command = command_of(req)
        cmd = command.name
        return await command.run(Call(daemon, req, asker.names, asker.origin, ready))
    except ClientGone:  # before RtdpdError: it is one
        reason = "the client closed its connection before it was carried out"
        asker.log("control.dropped", level="warning", cmd=cmd, reason=reason)
        return {"ok": False, "error": f"{cmd} not carried out: the client closed its connection first"}
    except (RtdpdError, ValueError) as exc:  # RequestError, MissionRefused, GripperError, InvalidArgument
        if asker.on_error is not None:
            asker.on_error(exc)
        asker.log("control.refused", level="warning", cmd=cmd, error=str(exc)[:300])
        return {"ok": False, "error": str(exc)}
    except Exception as exc:  # any bug anywhere below: one reply, one log line, the socket keeps serving
        if asker.on_error is not None:
            asker.on_error(exc)
        frame = traceback.extract_tb(exc.__traceback__)[-1]
        where = f"{Path(frame.filename).name}:{frame.lineno} in {frame.name}"
        asker.log(
            "control.internal_error",
            level="error",
            cmd=cmd,
            error=f"{type(exc).__name__}: {exc}"[:300],
            where=where,
            traceback="".join(traceback.format_exception(exc))[-4000:],
        )
        return {"ok": False, "error": f"internal error handling {cmd}: {type(exc).__name__} at {where}; logged"}
