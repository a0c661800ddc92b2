"""BATTERY_STATUS for the ``mavlink`` power backend (rtdpd.io.power), on the link's bounded threads."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any, Protocol


class _Link(Protocol):
    telemetry: Any

    def call(self, fn: Callable[..., Any], *args: Any, what: str, timeout_s: float | None = None) -> Awaitable[Any]: ...


class BatterySource:
    """The two calls the mavlink power backend makes (``set_rate_battery``,
    ``subscribe_battery``), served without the event loop's default executor."""

    def __init__(self, link: _Link) -> None:
        self._link = link

    async def set_rate_battery(self, rate_hz: float) -> None:
        link = self._link
        await link.call(link.telemetry.set_rate_battery, rate_hz, what="setting the battery telemetry rate")

    async def subscribe_battery(self) -> AsyncIterator[Any]:
        link = self._link
        loop = asyncio.get_running_loop()
        queue: asyncio.Queue[Any] = asyncio.Queue(maxsize=100)

        def on_battery(data: Any, _user_data: Any = None) -> None:
            with contextlib.suppress(RuntimeError):  # the loop is closing
                loop.call_soon_threadsafe(_put_newest, queue, data)

        handle = await link.call(link.telemetry.subscribe_battery, on_battery, what="subscribing to the battery")
        try:
            while True:
                yield await queue.get()
        finally:
            with contextlib.suppress(Exception):
                link.telemetry.unsubscribe_battery(handle)


def _put_newest(queue: asyncio.Queue[Any], item: Any) -> None:
    if queue.full():
        queue.get_nowait()
    queue.put_nowait(item)
