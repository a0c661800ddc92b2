"""The shared test helpers fail as they say: bounded waits name what they waited for, a call
that never answers is bounded too, and EventLog.wait wakes on a call from another thread."""

from __future__ import annotations

import asyncio
import socket
import threading

import pytest
from support import EventLog, free_udp_port, until, until_sync, wait_for


async def test_until_returns_once_true_and_fails_naming_what() -> None:
    flag = {"set": False}
    asyncio.get_running_loop().call_soon(flag.update, {"set": True})
    await until(lambda: flag["set"], 5.0, "the flag")
    with pytest.raises(AssertionError, match=r"timed out after 0\.05 s waiting for nothing"):
        await until(lambda: False, 0.05, "nothing")
    with pytest.raises(AssertionError, match=r"waiting for a thread"):
        until_sync(lambda: False, 0.05, "a thread")


async def test_wait_for_bounds_each_call_when_asked() -> None:
    async def never() -> bool:
        await asyncio.Event().wait()
        return True

    with pytest.raises(AssertionError, match=r"^silence: no answer within 0\.5 s"):
        await wait_for(never, 0.2, "silence", call_s=5.0)  # at least 0.5 s per call

    async def soon() -> bool:
        return True

    assert await wait_for(soon, 1.0, "at once") >= 0.0


async def test_event_log_wait_wakes_on_a_call_from_another_thread() -> None:
    log = EventLog(echo=False)
    log("early", "info", n=1)
    assert await log.wait("early", timeout_s=1.0) == {"n": 1}  # already there
    waiting = asyncio.ensure_future(log.wait("late", lambda f: f["n"] == 2, timeout_s=10.0))

    def two_calls() -> None:
        log("late", "warning", n=1)
        log("late", "warning", n=2)

    t = threading.Thread(target=two_calls)
    t.start()
    assert await waiting == {"n": 2}
    t.join()
    assert log.entries[-1] == ("late", "warning", {"n": 2}) and len(log.at_least("warning")) == 2
    with pytest.raises(AssertionError, match=r"waiting for the event never"):
        await log.wait("never", timeout_s=0.05)


def test_free_udp_port_can_be_bound() -> None:
    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))
