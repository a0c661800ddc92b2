"""Blocking calls with a deadline, on threads that can never hold the process hostage.

MAVSDK's calls block (a command waits for PX4's acknowledgement, a serial write waits for
the port) and some have been seen never to return. Run on the event loop's default
executor, such a call keeps ``asyncio.run`` waiting for ever at shutdown, and
``concurrent.futures.ThreadPoolExecutor`` joins its (non-daemon) workers at interpreter
exit. :class:`DaemonThreadPool` runs calls on daemon threads and never waits for a stuck
one; :func:`bounded` gives every call a timeout that names what was waited for.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import queue
import threading
from collections.abc import Callable
from typing import Any, TypeVar

from rtdpd.errors import LinkTimeout

T = TypeVar("T")

_STOP = object()


class DaemonThreadPool(concurrent.futures.ThreadPoolExecutor):
    """A fixed set of daemon worker threads fed from one queue.

    ``shutdown`` waits at most ``join_s`` per worker: a call stuck inside a C library is
    abandoned (it dies with the process) instead of blocking the shutdown. It subclasses
    ``ThreadPoolExecutor`` only because ``loop.set_default_executor`` insists on one; none
    of the base class's machinery (non-daemon workers joined at exit) is used.
    """

    def __init__(self, workers: int, name: str, join_s: float = 0.5) -> None:
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._join_s = join_s
        self._closed = False
        self._workers = [
            threading.Thread(target=self._work, name=f"{name}-{i}", daemon=True) for i in range(max(1, workers))
        ]
        for t in self._workers:
            t.start()

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            future, fn, args, kwargs = item
            if not future.set_running_or_notify_cancel():
                continue
            try:
                result = fn(*args, **kwargs)
            except BaseException as exc:
                future.set_exception(exc)
            else:
                future.set_result(result)

    def submit(self, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> concurrent.futures.Future[T]:
        if self._closed:
            raise RuntimeError("cannot schedule new calls after shutdown")  # the Executor contract
        future: concurrent.futures.Future[T] = concurrent.futures.Future()
        self._queue.put((future, fn, args, kwargs))
        return future

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        if self._closed:
            return
        self._closed = True
        if cancel_futures:
            while True:
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
                if item is not _STOP:
                    item[0].cancel()
        for _ in self._workers:
            self._queue.put(_STOP)
        if wait:
            for t in self._workers:
                t.join(self._join_s)


async def bounded(
    executor: concurrent.futures.Executor,
    fn: Callable[..., T],
    *args: Any,
    timeout_s: float,
    what: str,
    unanswered: str = "no answer from the vehicle",
    error: Callable[[str], Exception] = LinkTimeout,
) -> T:
    """``fn(*args)`` on ``executor``, awaited for at most ``timeout_s``.

    On timeout raises ``error`` (:class:`LinkTimeout` by default) saying ``what`` was waited
    for and ``unanswered``: a call that does not wait on the vehicle passes its own words and
    error (a planner's "the planner did not finish", :class:`rtdpd.errors.PlannerTimeout`), so
    it never reads as a silent vehicle. The thread is left to finish (or not) on its own, so the
    caller is never held by it. A ``TimeoutError`` raised by ``fn`` itself passes through.
    """
    loop = asyncio.get_running_loop()
    future = loop.run_in_executor(executor, fn, *args)
    # asyncio.timeout rather than wait_for, which in Python 3.11 can swallow a cancellation
    # that arrives as the call completes (the caller would then never stop).
    deadline = asyncio.timeout(timeout_s)
    try:
        async with deadline:
            return await future
    except TimeoutError as exc:
        if not deadline.expired():
            raise
        raise error(f"{what}: {unanswered} within {timeout_s:g} s") from exc
