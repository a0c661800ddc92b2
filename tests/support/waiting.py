"""Bounded waits. Each polls a condition that another task or thread makes true and fails
naming what it waited for; the bound is a guard against hanging, never a measurement.

The async waits count their bound on the running loop's clock: real seconds on an ordinary
loop, simulated seconds on rtdpd.sim.virtual_time's (where a poll costs no wall time)."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable


async def until(check: Callable[[], bool], timeout_s: float, what: str, period_s: float = 0.02) -> None:
    """Wait for ``check()``; fail naming ``what`` after ``timeout_s``."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not check():
        if loop.time() > deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        await asyncio.sleep(period_s)


def until_sync(check: Callable[[], bool], timeout_s: float, what: str, period_s: float = 0.005) -> None:
    """``until`` for tests without an event loop (a writer thread reaching a state)."""
    deadline = time.monotonic() + timeout_s
    while not check():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(period_s)


async def wait_for(
    check: Callable[[], Awaitable[bool]],
    timeout_s: float,
    what: str,
    period_s: float = 0.1,
    call_s: float | None = None,
) -> float:
    """Poll the coroutine ``check`` until it is true; return the seconds it took, fail naming ``what``.

    With ``call_s`` each call is bounded too (at most ``call_s``, at least 0.5 s, never past the
    overall bound by more than that): a vehicle that stops answering fails instead of hanging."""
    loop = asyncio.get_running_loop()
    start = loop.time()
    while True:
        left = timeout_s - (loop.time() - start)
        if left <= 0:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        if call_s is None:
            done = await check()
        else:
            bound = min(call_s, max(left, 0.5))
            try:
                done = await asyncio.wait_for(check(), bound)
            except TimeoutError:
                raise AssertionError(f"{what}: no answer within {bound:g} s") from None
        if done:
            return loop.time() - start
        await asyncio.sleep(period_s)
