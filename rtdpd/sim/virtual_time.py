"""An asyncio event loop on a simulated clock, so the daemon flies many times faster than real time.

The loop's ``time()`` is a virtual clock (seconds) that only moves when the loop has nothing
ready: instead of sleeping until its next timer, it jumps there. Real file descriptors are
still polled, with a zero timeout, so sockets keep working; a loop with no timer at all waits
on them for real (a thread that calls ``call_soon_threadsafe`` wakes it). Everything the loop
runs is therefore deterministic as long as nothing outside it (a thread, a socket) feeds it.

``rtdpd.clock.now()`` reads the same virtual seconds while :func:`run_virtual` runs, and the
loop's default executor is an :class:`InlineExecutor` (the call runs at submit): ``asyncio.to_thread``
and the mission's executor take no simulated time and never leave the loop's thread.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import selectors
import threading
import time
from collections.abc import Callable, Coroutine, Iterator, Mapping
from typing import Any, ParamSpec, TypeVar

from rtdpd import clock

T = TypeVar("T")
P = ParamSpec("P")


class VirtualClock:
    """Simulated seconds: read by the loop, ``rtdpd.clock`` and anything given :meth:`now`."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._now = float(start_s)
        self.jumps = 0  #: how many times the loop jumped to its next timer
        self.real_time_depth = 0  #: > 0: the clock follows the wall clock (see :func:`in_real_thread`)

    def now(self) -> float:
        return self._now

    def advance(self, seconds: float) -> None:
        """Move the clock forward (never back)."""
        if seconds > 0.0:
            self._now += seconds
            self.jumps += 1


class _JumpingSelector(selectors.DefaultSelector):
    """Polls the real descriptors without waiting; with none ready, jumps the clock by the timeout."""

    def __init__(self, virtual: VirtualClock) -> None:
        super().__init__()
        self._virtual = virtual

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        if self._virtual.real_time_depth > 0:  # a real thread is at work: wait for it as a real loop would
            start = time.monotonic()
            events = super().select(timeout)
            self._virtual.advance(time.monotonic() - start)
            return events
        if timeout is None:
            return super().select(None)  # no timer at all: only another thread or a socket can wake us
        events = super().select(0)
        if not events:
            self._virtual.advance(timeout)
        return events


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """A selector event loop whose ``time()`` is a :class:`VirtualClock`."""

    def __init__(self, virtual: VirtualClock | None = None) -> None:
        self.virtual = virtual or VirtualClock()
        super().__init__(_JumpingSelector(self.virtual))
        self._clock_resolution = 1e-9
        self.set_default_executor(InlineExecutor())

    def time(self) -> float:
        return self.virtual.now()


class InlineExecutor(concurrent.futures.ThreadPoolExecutor):
    """Runs each call at ``submit``, on the caller's thread, and returns its finished future.

    It subclasses ``ThreadPoolExecutor`` only because ``loop.set_default_executor`` insists on
    one; it never starts a thread. Use it as the daemon's ``pool=`` in simulated time (the
    factory signature is ``(workers, name)``: :meth:`factory`)."""

    def __init__(self, workers: int = 1, name: str = "inline") -> None:
        super().__init__(max_workers=1, thread_name_prefix=name)
        self.calls = 0

    @classmethod
    def factory(cls, workers: int, name: str) -> InlineExecutor:
        """The daemon's ``pool=`` signature."""
        return cls(workers, name)

    def submit(self, fn: Callable[P, T], /, *args: P.args, **kwargs: P.kwargs) -> concurrent.futures.Future[T]:
        future: concurrent.futures.Future[T] = concurrent.futures.Future()
        future.set_running_or_notify_cancel()
        self.calls += 1
        try:
            result = fn(*args, **kwargs)
        except BaseException as exc:  # the caller's future carries it, as a thread pool's would
            future.set_exception(exc)
        else:
            future.set_result(result)
        return future

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        return None  # no threads, nothing queued


async def in_real_thread(fn: Callable[P, T], /, *args: P.args, **kwargs: P.kwargs) -> T:
    """``fn(*args)`` on a thread of its own (a blocking client of the loop's sockets, such as the
    CLI), with the loop's clock following the wall clock meanwhile: the loop waits for the thread
    instead of jumping ahead of it. Outside a virtual-time loop this is ``asyncio.to_thread``."""
    loop = asyncio.get_running_loop()
    if not isinstance(loop, VirtualTimeLoop):
        return await asyncio.to_thread(fn, *args, **kwargs)
    done: asyncio.Future[T] = loop.create_future()

    def work() -> None:
        try:
            result = fn(*args, **kwargs)
        except BaseException as exc:
            loop.call_soon_threadsafe(_settle, done, None, exc)
        else:
            loop.call_soon_threadsafe(_settle, done, result, None)

    with _real_time(loop.virtual):
        threading.Thread(target=work, name="virtual-time-real-thread", daemon=True).start()
        return await done


def _settle(future: asyncio.Future[T], result: T | None, exc: BaseException | None) -> None:
    if future.done():
        return
    if exc is not None:
        future.set_exception(exc)
    else:
        future.set_result(result)  # type: ignore[arg-type]


@contextlib.contextmanager
def _real_time(virtual: VirtualClock) -> Iterator[None]:
    virtual.real_time_depth += 1
    try:
        yield
    finally:
        virtual.real_time_depth -= 1


def run_virtual(
    main: Coroutine[Any, Any, T],
    *,
    start_s: float = 0.0,
    exception_handler: Callable[[asyncio.AbstractEventLoop, Mapping[str, Any]], object] | None = None,
) -> T:
    """Run ``main`` to completion on a :class:`VirtualTimeLoop`, with ``rtdpd.clock`` on its clock.

    Like ``asyncio.run``: a fresh loop, the remaining tasks cancelled and async generators
    closed at the end, the loop closed. ``start_s`` is where the clock starts (a monotonic-like
    value keeps stamps positive)."""
    loop = VirtualTimeLoop(VirtualClock(start_s))
    if exception_handler is not None:
        loop.set_exception_handler(exception_handler)
    asyncio.set_event_loop(loop)
    try:
        with clock.installed(loop.time):
            try:
                return loop.run_until_complete(main)
            finally:
                _cancel_remaining(loop)
                loop.run_until_complete(loop.shutdown_asyncgens())
                loop.run_until_complete(loop.shutdown_default_executor())
    finally:
        asyncio.set_event_loop(None)  # as asyncio.run leaves it
        loop.close()


def _cancel_remaining(loop: asyncio.AbstractEventLoop) -> None:
    tasks = [t for t in asyncio.all_tasks(loop) if not t.done()]
    for task in tasks:
        task.cancel()
    if tasks:
        loop.run_until_complete(asyncio.gather(*tasks, return_exceptions=True))
    for task in tasks:
        if not task.cancelled() and task.exception() is not None:
            loop.call_exception_handler(
                {
                    "message": "unhandled exception in a task cancelled at the end",
                    "exception": task.exception(),
                    "task": task,
                }
            )
