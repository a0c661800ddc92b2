"""The daemon's background tasks, owned by one :class:`asyncio.TaskGroup`.

Tasks that outlive a mission (the set-point loop, the vehicle's identity, the link's
systems watch, a serial port's reopening, the ground-mode reset, the landing's log) are
started here instead of by loose ``create_task`` calls, so each has exactly one owner that
cancels and awaits it: :meth:`TaskSet.close`. A task that fails is logged and the others go on
(a failed ground-mode reset must not stop the set-point stream); one of a ``key`` runs at a time.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Coroutine
from typing import Any

from rtdpd.logtypes import Log


class TaskSet:
    """Background tasks in a TaskGroup entered by a host task of its own (:meth:`open`)."""

    def __init__(self, log: Log, name: str = "daemon-tasks") -> None:
        self._log = log
        self._name = name
        self._group: asyncio.TaskGroup | None = None
        self._host: asyncio.Task[None] | None = None
        self._keyed: dict[str, asyncio.Task[None]] = {}

    @property
    def open_(self) -> bool:
        return self._group is not None

    async def open(self) -> None:
        """Enter the group (in its host task); tasks may be spawned once this returns."""
        if self._host is not None:
            return
        ready = asyncio.Event()

        async def host() -> None:
            async with asyncio.TaskGroup() as group:
                self._group = group
                ready.set()
                await asyncio.Event().wait()  # until close() cancels: the group cancels and awaits its tasks

        self._host = asyncio.create_task(host(), name=self._name)
        await ready.wait()

    def running(self, key: str) -> bool:
        task = self._keyed.get(key)
        return task is not None and not task.done()

    def spawn(
        self, coro: Coroutine[Any, Any, object], name: str, *, key: str | None = None
    ) -> asyncio.Task[None] | None:
        """Run ``coro`` in the group; None (and ``coro`` closed) when one of ``key`` still runs or
        the group is closed."""
        group = self._group
        if group is None or (key is not None and self.running(key)):
            coro.close()
            return None
        task = group.create_task(self._guarded(coro, name), name=name)
        if key is not None:
            self._keyed[key] = task
        return task

    async def _guarded(self, coro: Coroutine[Any, Any, object], name: str) -> None:
        try:
            await coro
        except Exception as exc:  # logged; the group and its other tasks go on
            self._log("task.failed", level="error", task=name, error=repr(exc))

    async def close(self, timeout_s: float = 0.5) -> None:
        """Cancel every task and await them (at most ``timeout_s``)."""
        host, self._group = self._host, None
        if host is None or host.done():
            return
        host.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await asyncio.wait({host}, timeout=timeout_s)
