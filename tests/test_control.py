"""The control socket under floods and hostile requests: a real ControlServer around a real,
unstarted Daemon (no vehicle) on a Unix socket in tmp_path.

Nothing here sleeps to synchronise or asserts on time: tests wait for a logged event, a reply
or an EOF (with a generous guard so a regression fails instead of hanging).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import json
import logging
import os
import resource
import socket
import sys
import threading
from collections.abc import AsyncIterator, Awaitable, Callable
from pathlib import Path
from typing import Any

import pytest
from support import EventLog

from rtdpd.config import Config, replace_in
from rtdpd.errors import DaemonConflict
from rtdpd.service.control import (
    ACCEPT_SLACK,
    FD_RESERVE,
    MAX_DEPTH,
    ControlServer,
    handle_request,
    request,
)
from rtdpd.service.daemon import Daemon

GUARD_S = 20.0  # only so that a regression fails instead of hanging; never a measured bound


@dataclasses.dataclass
class Rig:
    daemon: Daemon
    server: ControlServer
    path: Path
    events: EventLog  # the server's log


@pytest.fixture
async def make_rig(tmp_path: Path) -> AsyncIterator[Callable[..., Awaitable[Rig]]]:
    rigs: list[Rig] = []

    async def make(name: str = "c.sock", **service: Any) -> Rig:
        cfg = replace_in(Config(), "service", socket_path=str(tmp_path / name), **service)
        events = EventLog(echo=False)
        daemon = Daemon(cfg)
        server = ControlServer(daemon, cfg.service.socket_path, log=events)
        await server.start()
        rig = Rig(daemon, server, Path(cfg.service.socket_path), events)
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        await rig.server.close()  # the daemon was never started: nothing of it to close


@pytest.fixture
async def rig(make_rig: Callable[..., Awaitable[Rig]]) -> Rig:
    return await make_rig()


class Client:
    """One asyncio connection: raw lines out, parsed reply lines in."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer

    @classmethod
    async def open(cls, path: Path) -> Client:
        reader, writer = await asyncio.open_unix_connection(str(path), limit=1 << 20)
        return cls(reader, writer)

    async def send(self, raw: bytes) -> None:
        self.writer.write(raw)
        await self.writer.drain()

    async def reply(self) -> dict[str, Any]:
        line = await asyncio.wait_for(self.reader.readline(), GUARD_S)
        assert line.endswith(b"\n"), f"no reply line, got {line!r}"
        reply = json.loads(line)
        assert isinstance(reply, dict) and reply["ok"] in (True, False)
        return reply

    async def ask(self, raw: bytes) -> dict[str, Any]:
        await self.send(raw)
        return await self.reply()

    async def until_eof(self) -> list[bytes]:
        """Every line the server still sends, until it closes the connection."""
        lines = []
        while line := await asyncio.wait_for(self.reader.readline(), GUARD_S):
            lines.append(line)
        return lines

    async def close(self) -> None:
        self.writer.close()
        with contextlib.suppress(ConnectionError):
            await self.writer.wait_closed()


def send_and_vanish(path: Path, raw: bytes) -> None:
    """Connect, send and close without yielding to the loop: the server cannot have read it yet."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.connect(str(path))
        s.sendall(raw)


START = b'{"cmd": "mission.start", "lambda": 0.5, "goal": [10, 0]}\n'
STATUS = b'{"cmd": "status"}\n'


def spy_on_start(monkeypatch: pytest.MonkeyPatch, daemon: Daemon) -> list[Any]:
    calls: list[Any] = []
    monkeypatch.setattr(daemon, "start_mission", calls.append)
    return calls


# --------------------------------------------------------------------------- floods


def _room_for(n: int) -> int:
    """Raise the soft fd limit for ``n`` client sockets in this process; fewer if the hard limit is low."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    want = n + 400
    if soft != resource.RLIM_INFINITY and soft < want:
        new = want if hard == resource.RLIM_INFINITY else min(hard, want)
        resource.setrlimit(resource.RLIMIT_NOFILE, (new, hard))
        soft = new
    return n if soft == resource.RLIM_INFINITY else min(n, soft - 400)


class Hammer(threading.Thread):
    """Opens idle connections as fast as it can, keeping the newest ``keep`` open."""

    def __init__(self, path: Path, total: int, keep: int) -> None:
        super().__init__(daemon=True)
        self.path, self.total, self.keep = path, total, keep
        self.stop = threading.Event()
        self.reached = threading.Event()  # ``total`` opened (or it failed)
        self.opened = 0
        self.errors: list[str] = []

    def run(self) -> None:
        socks: collections.deque[socket.socket] = collections.deque()
        try:
            while not self.stop.is_set() and (self.total <= 0 or self.opened < self.total):
                s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                s.settimeout(GUARD_S)
                try:
                    while True:
                        try:
                            s.connect(str(self.path))
                            break
                        except BlockingIOError:  # the listen queue is full: the server is behind
                            if self.stop.wait(0.001):
                                s.close()
                                return
                except OSError as exc:
                    s.close()
                    self.errors.append(str(exc))
                    return
                socks.append(s)
                self.opened += 1
                if self.opened == (self.total or self.keep):
                    self.reached.set()
                if len(socks) > self.keep:
                    socks.popleft().close()
            self.stop.wait()  # hold them open until told
        finally:
            self.reached.set()
            for s in socks:
                s.close()


async def test_idle_flood_leaves_room_for_the_pilot(rig: Rig, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING)
    cap = rig.server.connection_cap
    n = _room_for(1000)
    assert n > cap, "the fd limit is too low for a meaningful flood"
    hammer = Hammer(rig.path, total=n, keep=n)
    hammer.start()
    try:
        assert await asyncio.to_thread(hammer.reached.wait, GUARD_S)  # the loop serves meanwhile
        assert not hammer.errors
        # All n are open on the client side; the server holds at most its cap of them.
        status = await asyncio.to_thread(request, rig.path, {"cmd": "status"})
        assert status["ok"] is True and status["status"]["state"] == rig.daemon.state.value
        abort = await asyncio.to_thread(request, rig.path, {"cmd": "mission.abort"})
        assert abort["ok"] is True and abort["state"] == rig.daemon.state.value
    finally:
        hammer.stop.set()
        await asyncio.to_thread(hammer.join)
    stats = rig.server.stats
    assert stats["evicted"] >= n - cap and stats["peak"] <= cap
    assert 0 < len(rig.events.named("control.evicted")) <= 2 + stats["evicted"].bit_length()  # throttled
    assert not rig.events.named("control.internal_error") and not rig.events.named("control.accept_failed")
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]  # e.g. asyncio's accept() EMFILE


async def test_pilot_answered_while_the_flood_goes_on(rig: Rig, caplog: pytest.LogCaptureFixture) -> None:
    """A separate process, as the pilot's terminal is, asks while connections keep arriving."""
    caplog.set_level(logging.WARNING)
    n = _room_for(1000)
    hammer = Hammer(rig.path, total=0, keep=n)  # never stops opening new ones
    hammer.start()
    script = (
        "import json, sys\nfrom rtdpd.service.control import request\n"
        "for cmd in ('status', 'mission.abort'):\n"
        "    print(json.dumps(request(sys.argv[1], {'cmd': cmd})), flush=True)\n"
    )
    try:
        assert await asyncio.to_thread(hammer.reached.wait, GUARD_S)
        pilot = await asyncio.create_subprocess_exec(
            sys.executable, "-c", script, str(rig.path), stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE
        )
        out, err = await asyncio.wait_for(pilot.communicate(), GUARD_S * 3)
        opened_meanwhile = hammer.opened
    finally:
        hammer.stop.set()
        await asyncio.to_thread(hammer.join)
    assert pilot.returncode == 0, err.decode()
    status, abort = (json.loads(line) for line in out.decode().splitlines())
    assert status["ok"] is True and status["status"]["state"] == rig.daemon.state.value, status
    assert abort["ok"] is True and abort["state"] == rig.daemon.state.value
    assert opened_meanwhile > n and not hammer.errors
    assert rig.server.stats["peak"] <= rig.server.connection_cap
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]


SERVER_UNDER_A_LOW_FD_LIMIT = """
import asyncio, json, logging, resource, sys
resource.setrlimit(resource.RLIMIT_NOFILE, (100, 100))
logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
from rtdpd.config import Config, replace_in
from rtdpd.service.control import ControlServer
from rtdpd.service.daemon import Daemon

async def main():
    cfg = replace_in(Config(), "service", socket_path=sys.argv[1], max_connections=900)
    log = lambda event, **f: print(json.dumps({"event": event, **f}), flush=True)
    server = ControlServer(Daemon(cfg), cfg.service.socket_path, log=log)
    await server.start()
    print(json.dumps({"event": "ready", "cap": server.connection_cap}), flush=True)
    await asyncio.get_running_loop().run_in_executor(None, sys.stdin.read)  # until the test closes stdin
    print(json.dumps({"event": "stats", **server.stats}), flush=True)
    await server.close()

asyncio.run(main())
"""


async def test_cap_follows_the_fd_limit_so_accept_never_fails(tmp_path: Path) -> None:
    """A daemon with only 100 fds and max_connections 900: 1000 connections never make accept()
    fail (asyncio's "out of system resource" traceback) and the pilot is answered."""
    path = tmp_path / "low.sock"
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-c", SERVER_UNDER_A_LOW_FD_LIMIT, str(path),
        stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    assert proc.stdin is not None and proc.stdout is not None
    try:
        ready = json.loads(await asyncio.wait_for(proc.stdout.readline(), GUARD_S))
        assert ready["event"] == "ready" and ready["cap"] == 100 - FD_RESERVE - ACCEPT_SLACK
        n = _room_for(1000)
        hammer = Hammer(path, total=n, keep=n)
        hammer.start()
        try:
            assert await asyncio.to_thread(hammer.reached.wait, GUARD_S) and not hammer.errors
            status = await asyncio.to_thread(request, path, {"cmd": "status"})
        finally:
            hammer.stop.set()
            await asyncio.to_thread(hammer.join)
        assert status["ok"] is True
        proc.stdin.close()
        out, err = await asyncio.wait_for(proc.communicate(), GUARD_S)
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
    assert proc.returncode == 0, err.decode()
    events = [json.loads(line) for line in out.decode().splitlines()]
    stats = events[-1]
    assert stats["event"] == "stats" and stats["evicted"] >= n - ready["cap"] and stats["peak"] <= ready["cap"]
    assert not [e for e in events if e["event"] == "control.accept_failed"]
    assert "out of system resource" not in err.decode() and "Traceback" not in err.decode()


async def test_idle_connections_time_out(make_rig: Callable[..., Awaitable[Rig]]) -> None:
    rig = await make_rig(idle_timeout_s=0.2)
    silent = await Client.open(rig.path)
    partial = await Client.open(rig.path)
    await partial.send(b'{"cmd": "sta')  # a request that never ends
    answered = await Client.open(rig.path)
    assert (await answered.ask(STATUS))["ok"] is True
    for client in (silent, partial, answered):
        lines = await client.until_eof()
        assert len(lines) == 1 and "no request within 0.2 s" in json.loads(lines[0])["error"]
        await client.close()
    assert rig.server.stats["idle_closed"] == 3 and rig.server.connections == 0


async def test_cap_reached_with_every_slot_busy_refuses_the_newcomer(
    make_rig: Callable[..., Awaitable[Rig]],
) -> None:
    rig = await make_rig(max_connections=1)
    entered, release = asyncio.Event(), asyncio.Event()

    async def pause(cmd: str) -> None:
        entered.set()
        await release.wait()

    rig.server.before_execute = pause
    busy = await Client.open(rig.path)
    await busy.send(STATUS)
    await asyncio.wait_for(entered.wait(), GUARD_S)
    newcomer = await Client.open(rig.path)
    lines = await newcomer.until_eof()
    assert len(lines) == 1 and "too many requests in progress" in json.loads(lines[0])["error"]
    release.set()
    assert (await busy.reply())["ok"] is True
    # Now idle, the old connection makes room for a new one.
    rig.server.before_execute = None
    fresh = await Client.open(rig.path)
    assert (await fresh.ask(STATUS))["ok"] is True
    assert "make room" in json.loads((await busy.until_eof())[0])["error"]
    for c in (busy, newcomer, fresh):
        await c.close()


async def test_client_that_does_not_read_its_replies_is_closed(make_rig: Callable[..., Awaitable[Rig]]) -> None:
    rig = await make_rig(idle_timeout_s=0.2)
    hog = await Client.open(rig.path)
    hog.writer.write(STATUS * 20_000)  # megabytes of replies it never reads
    await rig.events.wait("control.slow_reader", timeout_s=GUARD_S)
    with contextlib.suppress(ConnectionError):
        replies = await hog.until_eof()
        assert len(replies) < 20_000
    fresh = await Client.open(rig.path)
    assert (await fresh.ask(STATUS))["ok"] is True
    await hog.close()
    await fresh.close()


# --------------------------------------------------------------------------- clients that have gone


async def test_start_from_a_client_gone_before_it_was_read_is_dropped(
    rig: Rig, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = spy_on_start(monkeypatch, rig.daemon)
    before = rig.daemon.state
    send_and_vanish(rig.path, START)
    dropped = await rig.events.wait("control.dropped", timeout_s=GUARD_S)
    assert dropped["cmd"] == "mission.start" and calls == []
    assert rig.daemon.state is before and rig.daemon.mission is None


async def test_start_from_a_client_gone_while_it_waited_is_dropped(rig: Rig, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = spy_on_start(monkeypatch, rig.daemon)
    entered, release = asyncio.Event(), asyncio.Event()

    async def pause(cmd: str) -> None:
        entered.set()
        await release.wait()

    rig.server.before_execute = pause
    # A client that stays: its start is carried out (here: recorded by the spy).
    staying = await Client.open(rig.path)
    await staying.send(START)
    await asyncio.wait_for(entered.wait(), GUARD_S)
    release.set()
    assert (await staying.reply())["ok"] is True and len(calls) == 1
    # A client that gives up while its request waits: not carried out.
    entered.clear()
    release.clear()
    leaving = await Client.open(rig.path)
    await leaving.send(START)
    await asyncio.wait_for(entered.wait(), GUARD_S)
    await leaving.close()
    release.set()
    dropped = await rig.events.wait("control.dropped", timeout_s=GUARD_S)
    assert dropped["cmd"] == "mission.start" and len(calls) == 1
    await staying.close()


async def test_goal_lambda_and_gripper_from_a_gone_client_are_dropped(
    rig: Rig, monkeypatch: pytest.MonkeyPatch
) -> None:
    done: list[str] = []
    monkeypatch.setattr(rig.daemon, "set_goal", lambda g: done.append("goal"))
    monkeypatch.setattr(rig.daemon, "set_lambda", lambda lam: done.append("lambda"))

    async def gripper(action: str) -> dict[str, Any]:
        done.append(action)
        return {}

    monkeypatch.setattr(rig.daemon, "gripper_command", gripper)
    send_and_vanish(
        rig.path,
        b'{"cmd": "mission.goal", "goal": [1, 2]}\n{"cmd": "mission.lambda", "lambda": 0.3}\n'
        b'{"cmd": "gripper", "action": "release"}\n{"cmd": "gripper", "action": "grab"}\n',
    )
    await rig.events.wait("control.dropped", lambda f: f["cmd"] == "gripper" and f["count"] == 2, GUARD_S)
    assert done == []
    assert {f["cmd"] for f in rig.events.named("control.dropped")} == {"mission.goal", "mission.lambda", "gripper"}


async def test_abort_from_a_gone_client_is_carried_out(rig: Rig, monkeypatch: pytest.MonkeyPatch) -> None:
    aborted = asyncio.Event()
    original = rig.daemon.abort

    async def abort(reason: str) -> Any:
        result = await original(reason)
        aborted.set()
        return result

    monkeypatch.setattr(rig.daemon, "abort", abort)
    send_and_vanish(rig.path, STATUS + b'{"cmd": "mission.abort"}\n')  # even queued behind another request
    await asyncio.wait_for(aborted.wait(), GUARD_S)
    assert not rig.events.named("control.dropped")


# --------------------------------------------------------------------------- the lock


async def test_second_server_refused_while_the_first_lives(rig: Rig, make_rig: Callable[..., Awaitable[Rig]]) -> None:
    inode = rig.path.stat().st_ino
    second = ControlServer(Daemon(rig.daemon.cfg), rig.path)
    with pytest.raises(DaemonConflict, match=rf"another rtdpd serve \(pid {os.getpid()}\) owns .*c\.sock; stop it"):
        second.acquire()  # what serve does before it connects to the autopilot
    with pytest.raises(DaemonConflict, match="systemctl stop rtdpd"):
        await second.start()
    assert rig.path.stat().st_ino == inode  # the socket was not touched
    assert (await asyncio.to_thread(request, rig.path, {"cmd": "status"}))["ok"] is True
    await rig.server.close()
    assert not rig.path.exists()
    assert (rig.path.parent / "c.sock.lock").read_text() == ""  # the lock file stays, without a pid
    # Once the first has gone, a new one can take over.
    await second.start()
    try:
        assert (rig.path.parent / "c.sock.lock").read_text() == f"{os.getpid()}\n"
        assert (await asyncio.to_thread(request, rig.path, {"cmd": "status"}))["ok"] is True
    finally:
        await second.close()


async def test_stale_socket_replaced_but_a_foreign_listener_kept(
    tmp_path: Path, make_rig: Callable[..., Awaitable[Rig]]
) -> None:
    stale = tmp_path / "stale.sock"
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.bind(str(stale))  # a crashed daemon's socket file: nobody listens any more
    assert stale.exists()
    rig = await make_rig("stale.sock")
    assert (await asyncio.to_thread(request, rig.path, {"cmd": "status"}))["ok"] is True

    foreign = tmp_path / "foreign.sock"
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as listener:
        listener.bind(str(foreign))
        listener.listen()
        server = ControlServer(Daemon(Config()), foreign)
        with pytest.raises(DaemonConflict, match="already listens"):
            await server.start()
        assert foreign.exists()
        server.acquire()  # the failed start released the lock
        await server.close()


# --------------------------------------------------------------------------- hostile requests


HOSTILE = [
    (b"[" * 3000 + b"\n", f"nested deeper than {MAX_DEPTH} levels"),
    (b'{"cmd": "status", "x": ' + b"[" * 2000 + b"]" * 2000 + b"}\n", "nested deeper"),
    (b'{"cmd": "mission.lambda", "lambda": ' + b"1" * 401 + b"}\n", "has 401 digits"),
    (b'{"cmd": "mission.lambda", "lambda": 0.' + b"3" * 400 + b"}\n", "too long"),
    (b'{"cmd": "mission.lambda", "lambda": 1e999}\n', "out of range"),
    (b'{"cmd": ["status"]}\n', "'cmd' must be a string"),
    (b'{"cmd": {"status": 1}}\n', "'cmd' must be a string"),
    (b'{"cmd": 3}\n', "'cmd' must be a string"),
    (b'{"cmd": NaN}\n', "'cmd' must be a string"),
    (b'{"cmd": "mission.lambda", "lambda": NaN}\n', "'lambda' must be a finite number, got NaN"),
    (b'{"cmd": "mission.start", "goal": [-Infinity, 0]}\n', "'goal[0]' must be a finite number"),
    (b'{"cmd": "status", "cmd": "mission.abort"}\n', "'cmd' is given twice"),
    (b'{"lambda": 1}\n', "'cmd' is required"),
    (b'{"cmd": "status\xff\xfe"}\n', "not UTF-8"),
    (b"\x00\x01\x02\x03\n", "not JSON"),
    (b"x" * 5000 + b"\n", "longer than 4096 bytes"),
    (b"\n", "request is empty"),
    (b"   \r\n", "request is empty"),
    (b'{"cmd": "status", "' + b"k" * 300 + b'": 1}\n', "unknown field(s) for status: kkkk"),
    (b'{"cmd": "' + b"z" * 3000 + b'"}\n', "unknown cmd 'zzz"),
    (b'{"cmd": "gripper", "action": ["grab"]}\n', "'action' must be grab, release or status"),
    (b'{"cmd": "mission.goal", "goal_gps": [1e308, 1e308]}\n', "not a position on Earth"),
]


async def test_hostile_requests_get_one_named_error_each(rig: Rig) -> None:
    before = rig.daemon.state
    client = await Client.open(rig.path)
    for raw, fragment in HOSTILE:
        reply = await client.ask(raw)
        assert reply["ok"] is False and fragment in reply["error"], (raw[:60], reply)
        assert len(reply["error"]) < 300  # a huge value is quoted cut short
        assert (await client.ask(STATUS))["ok"] is True  # and the connection still serves
    await client.close()
    assert not rig.events.named("control.internal_error")
    assert rig.daemon.state is before and rig.daemon.mission is None


async def test_a_line_longer_than_the_limit_arriving_in_pieces(rig: Rig) -> None:
    client = await Client.open(rig.path)
    for _ in range(3):
        await client.send(b"y" * 3000)  # no newline yet: 9000 bytes of one line
    await client.send(b"\n" + STATUS)
    assert "longer than 4096 bytes" in (await client.reply())["error"]
    assert (await client.reply())["ok"] is True  # the next line is read as a request of its own
    await client.close()


async def test_many_pipelined_requests_on_one_connection(rig: Rig) -> None:
    n = 3000  # more than the server buffers before it stops reading, and replies it must pace
    client = await Client.open(rig.path)
    client.writer.write((STATUS + b'{"cmd": "fly"}\n') * (n // 2))
    replies = [await client.reply() for _ in range(n)]
    assert [r["ok"] for r in replies] == [True, False] * (n // 2)
    await client.close()


async def test_unexpected_exception_is_one_reply_and_a_throttled_log(rig: Rig, monkeypatch: pytest.MonkeyPatch) -> None:
    def broken() -> dict[str, Any]:
        raise KeyError("energy")

    monkeypatch.setattr(rig.daemon, "status", broken)
    client = await Client.open(rig.path)
    for _ in range(20):
        reply = await client.ask(STATUS)
        assert reply["ok"] is False and "internal error handling status: KeyError" in reply["error"]
    await client.close()
    logged = rig.events.named("control.internal_error")
    assert [f["count"] for f in logged] == [1, 2, 4, 8, 16]
    assert "KeyError" in logged[0]["traceback"] and all("traceback" not in f for f in logged[1:])


async def test_handle_request_without_a_server_logs_one_line(
    caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    daemon = Daemon(Config())
    monkeypatch.setattr(daemon, "status", lambda: 1 / 0)
    with caplog.at_level(logging.WARNING, logger="rtdpd.control"):
        reply = await handle_request(daemon, STATUS)
    assert reply["ok"] is False and "ZeroDivisionError" in reply["error"]
    assert len(caplog.records) == 1 and "\n" not in caplog.records[0].getMessage()


def test_cli_request_never_half_closes(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """The daemon drops a changing command from a half-closed client, so the CLI must not do it."""
    shutdowns: list[int] = []
    original = socket.socket.shutdown
    monkeypatch.setattr(socket.socket, "shutdown", lambda self, how: shutdowns.append(how) or original(self, how))
    path = tmp_path / "echo.sock"
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as srv:
        srv.bind(str(path))
        srv.listen()

        def answer() -> None:
            conn, _ = srv.accept()
            with conn:
                data = b""
                while not data.endswith(b"\n"):
                    data += conn.recv(4096)
                conn.sendall(b'{"ok": true}\n')

        t = threading.Thread(target=answer)
        t.start()
        assert request(path, {"cmd": "status"}) == {"ok": True}
        t.join()
    assert shutdowns == []


async def test_a_refusal_in_the_journal_names_the_peer_that_sent_it(rig: Rig) -> None:
    client = await Client.open(rig.path)
    try:
        reply = await client.ask(b'{"cmd": "mission.lambda", "lambda": 7}\n')
    finally:
        await client.close()
    assert reply == {"ok": False, "error": "'lambda' must be within [0, 1], got 7"}
    refused = await rig.events.wait("control.refused", timeout_s=GUARD_S)
    assert refused["peer"] == f"pid {os.getpid()} uid {os.getuid()}" and refused["cmd"] == "mission.lambda"
