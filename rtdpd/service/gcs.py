"""Mission commands from a ground station: MAV_CMD_USER_1..5 in, COMMAND_ACK and STATUSTEXT out.

The daemon answers, as component ``gcs.component_id`` (191, MAV_COMP_ID_ONBOARD_COMPUTER) of the
vehicle's system, five COMMAND_LONG commands that QGroundControl, Mission Planner or pymavlink can
send through PX4's MAVLink forwarding (see :mod:`rtdpd.io.gcs_link`)::

    MAV_CMD_USER_1 (31010) start   p1 λ (NaN: planner.default_lambda)  p2 goal north m  p3 goal east m
                                   p4 flags: 1 take off, 2 land at the end, 4 return to A, 8 release at B
                                   p5 altitude m (NaN or 0: service.takeoff_altitude_m)
                                   p6 the return leg's λ (with flag 4; 0 or NaN: the outbound λ)  p7 0
    MAV_CMD_USER_2 (31011) goal    p1 north m  p2 east m (from A, as ``rtdpd mission goal``)
    MAV_CMD_USER_3 (31012) λ       p1 λ in [0, 1]
    MAV_CMD_USER_4 (31013) abort   (Hold where PX4 is in OFFBOARD, as ``rtdpd mission abort``)
    MAV_CMD_USER_5 (31014) status  the daemon's state and its reason, as an INFO STATUSTEXT

Each is turned into the control socket's request and carried out by
:func:`rtdpd.service.control.carry_out`, so the checks and refusals are the socket's own
(:mod:`rtdpd.service.request_rules`, :mod:`rtdpd.service.admission`, the battery check, the
daemon's); a refusal names the parameter (``param1 (lambda) must be within [0, 1]``). The answer
is one COMMAND_ACK:

==========================  ================  ==================================================
result                      result_param2     when
==========================  ================  ==================================================
ACCEPTED (0)                0                 carried out
TEMPORARILY_REJECTED (1)    2 REFUSED_NOW     valid, but not in this state (a mission running, the
                                              battery, taking off...); the same may work later
DENIED (2)                  1 BAD_PARAMETER   a parameter out of range or missing
DENIED (2)                  3 NOT_A_GCS       the sender's system is not in ``gcs.ground_stations``
UNSUPPORTED (3)             5 UNSUPPORTED     COMMAND_INT (send COMMAND_LONG), or not one of ours
FAILED (4)                  4 INTERNAL_ERROR  a bug in the daemon (logged with its place)
==========================  ================  ==================================================

with the reason as STATUSTEXT ("rtdpd: ..."; warning, error for FAILED), in 50-character chunks
joined by STATUSTEXT's ``id``/``chunk_seq`` when longer. Accepted commands need no text of their
own: the daemon's mission milestones ("rtdpd: mission lambda 0.7, goal ...", "rtdpd: goal ...",
"rtdpd: aborted: ...") already go to the ground station.

Policy: only commands addressed to our component (not broadcasts, which PX4 answers itself) from
a system listed in ``gcs.ground_stations`` (255: QGroundControl, Mission Planner, pymavlink's
default) are carried out. A retransmission (``confirmation`` > 0 of the same command and
parameters) gets the first answer again and is not carried out twice. Commands are carried out
one at a time, in the order they arrived.
"""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from rtdpd.errors import RequestError, RtdpdError
from rtdpd.io.gcs_link import GcsLink, ReceivedCommand
from rtdpd.logtypes import Log
from rtdpd.service.request_rules import SOCKET, Names

if TYPE_CHECKING:
    from rtdpd.config import GcsConfig
    from rtdpd.service.daemon import Daemon

START, GOAL, LAMBDA, ABORT, STATUS = 31010, 31011, 31012, 31013, 31014  # MAV_CMD_USER_1 .. 5
COMMANDS = {START: "start", GOAL: "goal", LAMBDA: "lambda", ABORT: "abort", STATUS: "status"}
FLAG_TAKEOFF, FLAG_LAND, FLAG_RETURN, FLAG_RELEASE = 1, 2, 4, 8
_ALL_FLAGS = FLAG_TAKEOFF | FLAG_LAND | FLAG_RETURN | FLAG_RELEASE

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# Our reason codes, in COMMAND_ACK.result_param2.
OK, BAD_PARAMETER, REFUSED_NOW, NOT_A_GCS, INTERNAL_ERROR, UNSUPPORTED_COMMAND = 0, 1, 2, 3, 4, 5
# MAV_SEVERITY
_WARNING, _ERROR, _INFO = 4, 3, 6

#: A STATUSTEXT's text field; a longer reason goes out in chunks, at most this many.
TEXT_BYTES = 50
MAX_CHUNKS = 4
#: How long a command's answer is kept for its retransmissions (QGroundControl retries after ~3 s).
RETRANSMIT_S = 10.0


#: How the request rules call each command's fields in a refusal: by the parameter they came in.
NAMES = {
    START: Names(
        {
            "lambda": "param1 (lambda)",
            "goal": "param2, param3 (goal north, east m)",
            "goal[0]": "param2 (goal north m)",
            "goal[1]": "param3 (goal east m)",
            "alt": "param5 (altitude m)",
            "lambda_return": "param6 (return lambda)",
        },
        {"return": "flag 4 (return) in param4"},
    ),
    GOAL: Names(
        {"goal": "param1, param2 (north, east m)", "goal[0]": "param1 (north m)", "goal[1]": "param2 (east m)"}
    ),
    LAMBDA: Names({"lambda": "param1 (lambda)"}),
}


@dataclass(frozen=True)
class Verdict:
    """The answer to one command: MAV_RESULT, our reason code, the text (None: no STATUSTEXT)."""

    result: int
    reason: int
    text: str | None = None


def _unused(params: tuple[float | None, ...], first: int) -> Verdict | None:
    """PX4's rule: a command with values in slots it does not use is refused, not half-read."""
    for i in range(first, len(params)):
        if params[i] not in (None, 0.0):
            return Verdict(DENIED, BAD_PARAMETER, f"param{i + 1} is not used by this command: send 0 or NaN")
    return None


def _start_request(p: tuple[float | None, ...]) -> dict[str, object] | Verdict:
    if p[1] is None or p[2] is None:
        return Verdict(DENIED, BAD_PARAMETER, "param2 and param3 (goal north, east m from A) are required")
    flags = 0.0 if p[3] is None else p[3]
    if flags != int(flags) or not 0 <= flags <= _ALL_FLAGS:
        return Verdict(DENIED, BAD_PARAMETER, f"param4 (flags) must be a sum of 1, 2, 4, 8; got {flags:g}")
    bits = int(flags)
    req: dict[str, object] = {"cmd": "mission.start", "goal": [p[1], p[2]]}
    if p[0] is not None:
        req["lambda"] = p[0]
    req |= {"takeoff": bool(bits & FLAG_TAKEOFF), "land": bool(bits & FLAG_LAND)}
    req |= {"return": bool(bits & FLAG_RETURN), "release_at_goal": bool(bits & FLAG_RELEASE)}
    if p[4] not in (None, 0.0):
        req["alt"] = p[4]
    if p[5] not in (None, 0.0):  # 0 as NaN: QGroundControl's actions send 0 for a parameter left out
        req["lambda_return"] = p[5]
    return _unused(p, 6) or req


def request_for(cmd: ReceivedCommand) -> dict[str, object] | Verdict:
    """The control socket's request for a ground station's command, or why there is none."""
    if cmd.command not in COMMANDS:
        return Verdict(UNSUPPORTED, UNSUPPORTED_COMMAND, f"command {cmd.command} is not one of rtdpd's")
    if cmd.kind != "COMMAND_LONG":
        return Verdict(UNSUPPORTED, UNSUPPORTED_COMMAND, "send rtdpd's commands as COMMAND_LONG")
    p = cmd.params
    if cmd.command == START:
        return _start_request(p)
    if cmd.command == GOAL:
        if p[0] is None or p[1] is None:
            return Verdict(DENIED, BAD_PARAMETER, "param1 and param2 (goal north, east m from A) are required")
        return _unused(p, 2) or {"cmd": "mission.goal", "goal": [p[0], p[1]]}
    if cmd.command == LAMBDA:
        if p[0] is None:
            return Verdict(DENIED, BAD_PARAMETER, "param1 (lambda, 0 to 1) is required")
        return _unused(p, 1) or {"cmd": "mission.lambda", "lambda": p[0]}
    if cmd.command == STATUS:
        return _unused(p, 0) or {"cmd": "status"}
    return _unused(p, 0) or {"cmd": "mission.abort"}


def verdict_for(reply: dict[str, Any], error: BaseException | None) -> Verdict:
    """The answer for the control commands' ``reply`` (``error``: the exception behind a refusal;
    the reply's text already names the parameters, :data:`NAMES`)."""
    if reply.get("ok"):
        status = reply.get("status")
        if isinstance(status, dict):  # MAV_CMD_USER_5: the state and why, as `rtdpd status` heads it
            return Verdict(ACCEPTED, OK, f"{status.get('state', '?')}: {status.get('reason', '')}")
        said = reply.get("result")
        text = said if isinstance(said, str) and said.startswith("nothing to abort") else None
        return Verdict(ACCEPTED, OK, text)
    text = str(reply.get("error", "refused"))
    if isinstance(error, RequestError):
        return Verdict(DENIED, BAD_PARAMETER, text)
    if error is not None and not isinstance(error, (RtdpdError, ValueError)):  # a bug below the commands
        return Verdict(FAILED, INTERNAL_ERROR, text)
    return Verdict(TEMPORARILY_REJECTED, REFUSED_NOW, text)


def chunks(text: str) -> list[str]:
    """``text`` as STATUSTEXT texts: one if it fits, else full 50-byte chunks and a shorter last one
    (a receiver takes a chunk shorter than 50 for the last), at most :data:`MAX_CHUNKS`."""
    text = " ".join(text.split()).encode("ascii", "replace").decode("ascii")
    if len(text) <= TEXT_BYTES:
        return [text]
    room = TEXT_BYTES * MAX_CHUNKS - 1
    if len(text) > room:
        text = text[: room - 3] + "..."
    out = [text[i : i + TEXT_BYTES] for i in range(0, len(text), TEXT_BYTES)]
    if len(out[-1]) == TEXT_BYTES:
        out.append("")
    return out


def refuse_source(cmd: ReceivedCommand, ground_stations: tuple[int, ...]) -> Verdict | None:
    """None if ``cmd`` comes from a ground station we take commands from."""
    if cmd.source[0] in ground_stations:
        return None
    listed = ", ".join(str(s) for s in ground_stations) or "none"
    why = f"system {cmd.source[0]} is not a ground station here (gcs.ground_stations: {listed})"
    return Verdict(DENIED, NOT_A_GCS, why)


_Key = tuple[tuple[int, int], int, tuple[float | None, ...]]


def _key(cmd: ReceivedCommand) -> _Key:
    return (cmd.source, cmd.command, cmd.params)


class GroundStationCommands:
    """Receives the commands on MAVSDK's threads, carries them out one by one on the loop."""

    def __init__(self, daemon: Daemon, cfg: GcsConfig, log: Log) -> None:
        self.daemon = daemon
        self.cfg = cfg
        self.log = log
        self.link: GcsLink | None = None
        self._queue: asyncio.Queue[ReceivedCommand] = asyncio.Queue(maxsize=16)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._task: asyncio.Task[None] | None = None
        self._last: tuple[_Key, float, Verdict] | None = None
        self._text_id = 0

    async def start(self) -> bool:
        """Become component ``gcs.component_id`` on the autopilot link (after the daemon connected).

        False, with a warning, if MAVSDK cannot give us that component: the daemon serves on
        without ground-station commands (the control socket still works)."""
        mavsdk = self.daemon.link.mavsdk
        self._loop = asyncio.get_running_loop()
        try:
            if mavsdk is None:
                raise RuntimeError("the daemon is not connected to the autopilot")
            self.link = await asyncio.wait_for(
                asyncio.to_thread(GcsLink, mavsdk, self.cfg.component_id, COMMANDS, self._from_mavsdk), 5.0
            )
        except Exception as exc:
            error = f"{type(exc).__name__}: {exc}"[:300]
            self.log("gcs.unavailable", level="warning", component_id=self.cfg.component_id, error=error,
                     note="no ground-station commands; the control socket works")  # fmt: skip
            return False
        self._task = asyncio.create_task(self._work(), name="gcs-commands")
        self.log("gcs.listening", component_id=self.cfg.component_id, ground_stations=list(self.cfg.ground_stations))
        return True

    def _from_mavsdk(self, cmd: ReceivedCommand) -> None:
        loop = self._loop
        if loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._enqueue, cmd)

    def _enqueue(self, cmd: ReceivedCommand) -> None:
        try:
            self._queue.put_nowait(cmd)
        except asyncio.QueueFull:  # a flood: the pilot's own commands come one by one
            self.log("gcs.dropped", level="warning", command=cmd.command, source=list(cmd.source))

    async def _work(self) -> None:
        while True:
            cmd = await self._queue.get()
            try:
                await self.handle(cmd)
            except Exception as exc:  # the command's answer is lost; the next one is served
                self.log("gcs.internal_error", level="error", error=f"{type(exc).__name__}: {exc}"[:300])

    async def handle(self, cmd: ReceivedCommand) -> Verdict | None:
        """Answer one command (None: not ours to answer, a broadcast)."""
        if cmd.target[1] != self.cfg.component_id:
            return None  # a broadcast: PX4 answers it
        loop = asyncio.get_running_loop()
        key = _key(cmd)
        last = self._last
        if cmd.confirmation > 0 and last is not None and last[0] == key and loop.time() - last[1] < RETRANSMIT_S:
            await self._send(cmd, last[2], text=False)
            return last[2]
        verdict = refuse_source(cmd, self.cfg.ground_stations) or await self._carry_out(cmd)
        self._last = (key, loop.time(), verdict)
        level = "info" if verdict.result == ACCEPTED else "warning"
        self.log("gcs.command", level=level, command=COMMANDS.get(cmd.command, cmd.command), source=list(cmd.source),
                 params=[v for v in cmd.params], result=verdict.result, reason=verdict.text)  # fmt: skip
        await self._send(cmd, verdict, text=True)
        return verdict

    async def _carry_out(self, cmd: ReceivedCommand) -> Verdict:
        from rtdpd.service.control.commands import carry_out

        req = request_for(cmd)
        if isinstance(req, Verdict):
            return req
        errors: list[BaseException] = []

        def log(event: str, **fields: Any) -> None:  # a refusal is in gcs.command; a bug is logged here
            if event == "control.internal_error":
                self.log("gcs.internal_error", source=list(cmd.source), **fields)

        names = NAMES.get(cmd.command, SOCKET)
        reply = await carry_out(
            self.daemon, req, names=names, log=log, origin="the ground station", on_error=errors.append
        )
        return verdict_for(reply, errors[-1] if errors else None)

    async def _send(self, cmd: ReceivedCommand, verdict: Verdict, *, text: bool) -> None:
        link = self.link
        if link is None:
            return
        texts = chunks("rtdpd: " + verdict.text) if text and verdict.text else []
        severity = _ERROR if verdict.result == FAILED else (_INFO if verdict.result == ACCEPTED else _WARNING)
        text_id = 0
        if len(texts) > 1:
            self._text_id = self._text_id % 65535 + 1
            text_id = self._text_id

        def send() -> None:
            link.send_ack(cmd, verdict.result, verdict.reason)
            for seq, t in enumerate(texts):
                link.send_text(t, severity, text_id, seq)

        try:
            await asyncio.wait_for(asyncio.to_thread(send), 2.0)
        except Exception as exc:  # a link error: the ground station times out and may retry
            self.log("gcs.send_failed", level="warning", command=cmd.command, error=str(exc)[:200])

    async def close(self) -> None:
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        link, self.link = self.link, None
        if link is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(asyncio.to_thread(link.close), 2.0)
