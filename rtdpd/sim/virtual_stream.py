"""One mission's offboard set-points to the virtual vehicle, as the MAVSDK link sends them.

Like :class:`rtdpd.io.link.OffboardStream`: a post never blocks and is sent at once; while the
loop posts nothing new the newest set-point is repeated one period later, for at most
``repeat_for_s`` (:class:`rtdpd.io.realtime.SenderClock`, the same schedule); and MAVSDK's
offboard plugin re-sends the last set-point at 20 Hz on its own until the stream is silenced
(the plugin destroyed). Set-points are SET_POSITION_TARGET_LOCAL_NED with MAVSDK's velocity
mask, so the vehicle sees what a wire would carry. Here a task on the loop does the sending.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from typing import Any

from rtdpd import clock
from rtdpd.errors import LinkError, LinkTimeout
from rtdpd.io.realtime import Priority, SenderClock, SenderSettings

#: MAVSDK's offboard plugin re-sends the last set-point this often (s) until it is destroyed.
MAVSDK_RESEND_S = 0.05
#: set_velocity_ned: velocity and yaw used, position, acceleration and yaw rate ignored.
VELOCITY_YAW_MASK = 0x09C7
_MAV_FRAME_LOCAL_NED = 1


class VirtualSetpointStream:
    """A :class:`rtdpd.io.vehicle_link.SetpointStream` over ``deliver`` (the vehicle's port)."""

    def __init__(
        self,
        deliver: Callable[[Any], None],
        encoder: Any,
        target_system: int,
        sender: SenderSettings | None = None,
    ) -> None:
        self._deliver = deliver
        self._mav = encoder
        self._target = target_system
        self._sender = sender or SenderSettings()
        self._sched = SenderClock(self._sender.period_s, self._sender.repeat_for_s)
        self._pending: tuple[tuple[float, float, float], float] | None = None
        self._newest: tuple[tuple[float, float, float], float] | None = None
        self._silenced = False
        self._wake = asyncio.Event()
        self._first_sent = asyncio.Event()
        self.priority = Priority("virtual (the loop's task)")
        self.post_times: list[float] = []
        self.send_times: list[float] = []  # our sends (fresh and repeats), not MAVSDK's re-sends
        self.repeats = 0
        self.resends = 0  # MAVSDK's own 20 Hz re-sends of the last set-point
        self.last_send_s: float | None = None
        self.errors = 0
        self.last_error: str | None = None
        self._task = asyncio.get_running_loop().create_task(self._run(), name="virtual-setpoints")

    @property
    def silenced(self) -> bool:
        return self._silenced

    @property
    def sent(self) -> int:
        return len(self.send_times)

    def post(self, velocity_ned: tuple[float, float, float], yaw_deg: float) -> None:
        if self._silenced:
            return
        self._pending = (velocity_ned, yaw_deg)
        now = clock.now()
        self._sched.posted(now)
        self.post_times.append(now)
        self._wake.set()

    def silence(self) -> None:
        if self._silenced:
            return
        self._silenced = True
        self._task.cancel()

    async def wait_first_send(self, timeout_s: float) -> None:
        try:
            async with asyncio.timeout(timeout_s):
                await self._first_sent.wait()
        except TimeoutError:
            raise LinkTimeout(f"the first set-point did not go out within {timeout_s:g} s") from None

    def _send(self, item: tuple[tuple[float, float, float], float]) -> bool:
        """One set-point to the vehicle; False (counted, never fatal) when the link cannot send."""
        (vn, ve, vd), yaw_deg = item
        t_ms = int(clock.now() * 1000) & 0xFFFFFFFF
        zero = (0.0, 0.0, 0.0)
        msg = self._mav.set_position_target_local_ned_encode(
            t_ms, self._target, 1, _MAV_FRAME_LOCAL_NED, VELOCITY_YAW_MASK, *zero, vn, ve, vd, *zero,
            math.radians(yaw_deg), 0.0,
        )  # fmt: skip
        try:
            self._deliver(msg)
        except LinkError as exc:  # the link was closed under the stream
            self.errors += 1
            self.last_error = str(exc)
            return False
        return True

    async def _run(self) -> None:
        last_any = -math.inf
        while True:
            now = clock.now()
            fresh = self._pending is not None
            wait = self._sched.wait_s(now, fresh)
            if wait is not None and wait <= 0.0:
                item = self._pending if fresh else self._newest
                self._pending = None
                if item is not None:
                    self._newest = item
                    self._sched.sent(now, fresh)  # the schedule follows attempts, failed ones too
                    if not self._send(item):
                        continue
                    self.repeats += not fresh
                    self.last_send_s = now
                    self.send_times.append(now)
                    last_any = now
                    self._first_sent.set()
                    continue
                wait = None
            resend_in = last_any + MAVSDK_RESEND_S - now if self._newest is not None else None
            if resend_in is not None and resend_in <= 0.0 and self._newest is not None:
                self._send(self._newest)
                self.resends += 1
                last_any = now
                continue
            bound = min(x for x in (wait, resend_in, math.inf) if x is not None)
            self._wake.clear()
            try:
                async with asyncio.timeout(None if math.isinf(bound) else bound):
                    await self._wake.wait()
            except TimeoutError:
                pass
