"""One mission's offboard set-point stream to PX4 through MAVSDK (:class:`OffboardStream`).

Its own MAVSDK Offboard plugin and its own sender thread: destroying the plugin ends MAVSDK's
automatic 20 Hz re-send without any mode command — the only way to go silent without
overriding PX4 — and a stream once silenced can never speak again, so an old mission cannot
reach PX4. The thread paces real hardware, so it keeps ``time.monotonic`` (its ``clock`` is
injectable for tests).
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
from collections.abc import Callable
from typing import Any

from rtdpd.errors import LinkTimeout
from rtdpd.io.realtime import Priority, SenderClock, SenderSettings, raise_this_thread
from rtdpd.logtypes import Log


def _quiet(event: str, **kw: object) -> None:
    return None


class OffboardStream:
    """One mission's velocity set-points to PX4.

    :meth:`post` never blocks: the newest set-point wins and a sender thread of its own hands
    it to MAVSDK, so a slow serial port or a stuck MAVSDK call delays only that thread (the
    watchdog sees its :attr:`last_send_s` age). While the loop is late the thread repeats the
    newest set-point on its own clock, at a priority of its own (:mod:`rtdpd.io.realtime`).
    :meth:`silence` destroys the MAVSDK Offboard plugin, which ends MAVSDK's 20 Hz re-send of
    the last set-point, and stops the thread.
    """

    def __init__(
        self,
        system: Any,
        name: str = "rtdpd-setpoints",
        *,
        sender: SenderSettings | None = None,
        log: Log | None = None,
        plugin: Any = None,
        clock: Callable[[], float] = time.monotonic,
        wait: Callable[[threading.Condition, float | None], object] | None = None,
    ) -> None:
        """``sender``: its rate, priority and repeat bound (:mod:`rtdpd.io.realtime`); ``plugin``,
        ``clock`` and ``wait`` (how the thread waits on its condition) are for tests."""
        if plugin is None:
            from mavsdk.plugins.offboard import Offboard

            plugin = Offboard(system)
        self._plugin: Any = plugin
        self._cond = threading.Condition()
        self._pending: tuple[tuple[float, float, float], float] | None = None
        self._silenced = False
        self._sender = sender or SenderSettings()
        self._log = log or _quiet
        self._clock = clock
        self._wait = wait or (lambda cond, timeout: cond.wait(timeout))
        self._sched = SenderClock(self._sender.period_s, self._sender.repeat_for_s)
        self._newest: tuple[tuple[float, float, float], float] | None = None  # the last one handed over
        self.priority: Priority | None = None  # what the sender thread got, once it runs
        self.post_times: list[float] = []  # the loop's posts (fresh set-points), monotonic
        self.repeats = 0  # sends that repeated the newest set-point while the loop was late
        self.send_times: list[float] = []  # completed sends (monotonic), appended by the sender thread
        self.last_send_s: float | None = None
        self.errors = 0
        self.last_error: str | None = None
        self._first_sent = threading.Event()
        self.destroyed = threading.Event()  # MAVSDK's plugin (and its re-send) is gone
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    @property
    def silenced(self) -> bool:
        return self._silenced

    @property
    def sent(self) -> int:
        return len(self.send_times)

    def post(self, velocity_ned: tuple[float, float, float], yaw_deg: float) -> None:
        with self._cond:
            if self._silenced:
                return
            self._pending = (velocity_ned, yaw_deg)
            now = self._clock()
            self._sched.posted(now)
            self.post_times.append(now)
            self._cond.notify()

    def _next(self) -> tuple[tuple[tuple[float, float, float], float], bool] | None:
        """Wait (holding the condition) for what to send next and whether it is fresh; None: silenced."""
        while not self._silenced:
            wait = self._sched.wait_s(self._clock(), self._pending is not None)
            if wait is not None and wait <= 0.0:
                fresh = self._pending is not None
                item = self._pending if fresh else self._newest
                self._pending = None
                if item is not None:
                    self._newest = item
                    return item, fresh
                wait = None
            self._wait(self._cond, wait)
        return None

    def _run(self) -> None:
        from mavsdk.plugins.offboard import VelocityNedYaw

        # Once, before the first send: the priority this thread may have, and the log line saying so.
        self.priority = raise_this_thread(self._sender)
        self._log("setpoints.sender", level="info" if self.priority.refused is None else "warning",
                  priority=self.priority.got, refused=self.priority.refused)  # fmt: skip
        while True:
            with self._cond:
                nxt = self._next()
                if nxt is None:
                    return
                plugin = self._plugin
                ((vn, ve, vd), yaw), fresh = nxt
                self._sched.sent(self._clock(), fresh)  # the grid follows send attempts, failed ones too
            try:
                plugin.set_velocity_ned(VelocityNedYaw(vn, ve, vd, yaw))
            except Exception as exc:  # a MAVSDK error or a destroyed plugin: counted, never fatal here
                self.errors += 1
                self.last_error = str(exc)
                continue
            now = self._clock()
            self.repeats += not fresh
            self.last_send_s = now
            self.send_times.append(now)
            self._first_sent.set()

    async def wait_first_send(self, timeout_s: float) -> None:
        ok = await asyncio.to_thread(self._first_sent.wait, timeout_s)
        if not ok:
            raise LinkTimeout(
                f"the first set-point did not go out within {timeout_s:g} s ({self.last_error or 'no error'})"
            )

    def start_call(self) -> Callable[[], Any]:
        """The blocking ``offboard.start()`` of this stream's plugin (for ``MavsdkLink.send_action``)."""
        start: Callable[[], Any] = self._plugin.start
        return start

    def silence(self) -> None:
        """Stop for good, from any thread, without waiting: our sender stops at once, and MAVSDK's
        re-send stops when the plugin is destroyed — by a thread of its own, after the sender's
        last call has returned (destroying it under a call in flight would free what that call
        uses), so a sender stuck on a serial port never holds up the caller."""
        with self._cond:
            if self._silenced:
                return
            self._silenced = True
            self._cond.notify()

        def destroy() -> None:
            self._thread.join()
            with contextlib.suppress(Exception):
                self._plugin.destroy()
            self.destroyed.set()

        threading.Thread(target=destroy, name="rtdpd-setpoints-end", daemon=True).start()
