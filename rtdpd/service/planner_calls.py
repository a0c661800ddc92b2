"""Planner work off the event loop, bounded, and what its failures are called.

A table build or a sweep that takes too long is the planner's, not the vehicle's: it is
reported as the planner timing out, with the call and the bound (the vehicle link's
``bounded`` would call it "no answer from the vehicle").
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from concurrent.futures import Executor
from typing import TypeVar

from rtdpd.errors import MissionFailed as MissionFailed
from rtdpd.errors import PlannerTimeout as PlannerTimeout

T = TypeVar("T")


async def plan_bounded(executor: Executor | None, fn: Callable[..., T], *args: object, timeout_s: float,
                       what: str) -> T:  # fmt: skip
    """``fn(*args)`` on ``executor`` (the loop's default one: None), awaited for at most ``timeout_s``;
    :class:`PlannerTimeout` names ``what`` and the bound. The thread finishes (or not) on its own."""
    future = asyncio.get_running_loop().run_in_executor(executor, fn, *args)
    try:
        async with asyncio.timeout(timeout_s):
            return await future
    except TimeoutError as exc:
        raise PlannerTimeout(f"the planner timed out: {what} took more than {timeout_s:g} s") from exc
