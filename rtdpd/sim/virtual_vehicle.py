"""The test vehicle stepped by a task on the event loop, in the loop's time.

On a :class:`rtdpd.sim.virtual_time.VirtualTimeLoop` that time is simulated, so PX4's control,
physics, failsafes and message streams run exactly as fast as the daemon can follow them. The
vehicle's virtual port hands each message it sends to every listener (a link connects, closes,
and a new daemon may connect again: the vehicle flies on between them, as a real one would).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from typing import Any

from rtdpd.errors import SimulationError
from rtdpd.sim.vehicle import TestVehicle, VirtualPort

#: How often the task steps the vehicle (s): PX4's fastest stream here (ATTITUDE) is 50 Hz, and a
#: command delivered to the port is handled at the next step, as a wire's latency would.
TICK_S = 0.01

Listener = Callable[[Any], None]


class VirtualVehicle:
    """``vehicle`` (built with ``TestVehicle.virtual``) stepped to the loop's time every ``tick_s``."""

    def __init__(self, vehicle: TestVehicle, tick_s: float = TICK_S) -> None:
        self.vehicle = vehicle
        self.port: VirtualPort = vehicle.port
        self.tick_s = tick_s
        self._listeners: list[Listener] = []
        self._task: asyncio.Task[None] | None = None
        self._offset_s = 0.0  # loop time - vehicle sim time
        self.port.on_message = self._dispatch

    @property
    def system_id(self) -> int:
        return self.vehicle.system_id

    def listen(self, listener: Listener) -> None:
        """Call ``listener(msg)`` with every message the vehicle sends from now on."""
        self._listeners.append(listener)

    def unlisten(self, listener: Listener) -> None:
        with contextlib.suppress(ValueError):
            self._listeners.remove(listener)

    def deliver(self, msg: Any) -> None:
        """A message for the vehicle; handled at its next step (the next tick)."""
        self.port.deliver(msg)

    def _dispatch(self, msg: Any) -> None:
        for listener in list(self._listeners):
            listener(msg)

    def start(self) -> None:
        """Start stepping (on the running loop); the vehicle's simulated time follows the loop's."""
        if self._task is not None:
            return
        loop = asyncio.get_running_loop()
        self._offset_s = loop.time() - self.vehicle.sim_s
        self._task = loop.create_task(self._run(), name="virtual-vehicle")

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            self.vehicle.step_to(loop.time() - self._offset_s)
            await asyncio.sleep(self.tick_s)

    def sim_at(self, loop_time_s: float) -> float:
        """The vehicle's simulated time at a time of the loop."""
        return loop_time_s - self._offset_s

    async def stop(self) -> None:
        """Stop stepping and close the port; an error the vehicle's step raised is raised here
        (a simulation that stopped on a bug must fail the test that flew it, not look like a
        lost link)."""
        task, self._task = self._task, None
        failed: BaseException | None = None
        if task is not None and task.done():
            failed = None if task.cancelled() else task.exception()
        elif task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._listeners.clear()
        self.vehicle.stop()
        if failed is not None:
            raise SimulationError(f"the virtual vehicle stopped: {failed!r}") from failed

    @property
    def running(self) -> bool:
        return self._task is not None and not self._task.done()
