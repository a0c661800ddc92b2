"""The watchdog thread: the part of the daemon that still acts when the event loop cannot.

MAVSDK re-sends the last set-point at 20 Hz on its own, so a stuck loop, a hung planner or a
sender thread blocked on a serial port would leave PX4 flying a stale velocity and never
trip its offboard-loss failsafe. Every ``watchdog_s / 5`` the thread checks the loop's
heartbeat, the planner's busy time and the set-point sender's last send; beyond
``watchdog_s`` it does exactly two things: commands Hold without waiting (only if PX4 is
freshly known to be in OFFBOARD — never over a failsafe), and asks the loop to end the
mission. It reads; it never writes the daemon's state.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

from rtdpd import clock


@dataclass(frozen=True)
class Beats:
    """What the watchdog reads, all monotonic times (None: not applicable now)."""

    streaming: bool  # a mission is streaming set-points
    loop_s: float  # last tick of the set-point loop
    planner_busy_since_s: float | None  # a mission step started and not yet finished
    last_send_s: float | None  # last set-point the sender thread handed to MAVSDK


class Watchdog:
    def __init__(
        self,
        bound_s: float,
        read: Callable[[], Beats],
        hold: Callable[[], bool],
        fire: Callable[[str], None],
        log: Callable[..., None],
    ) -> None:
        self.bound_s = bound_s
        self._read = read
        self._hold = hold
        self._fire = fire
        self._log = log
        self._stop = threading.Event()
        self._armed = True
        self.fired: list[str] = []
        self._thread = threading.Thread(target=self._run, name="rtdpd-watchdog", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(1.0)

    def rearm(self) -> None:
        """A new mission starts: one firing per mission."""
        self._armed = True

    def check(self, beats: Beats, now: float) -> str | None:
        """Why the daemon is stalled now, or None."""
        if not beats.streaming:
            return None
        bound = self.bound_s
        if now - beats.loop_s > bound:
            return f"set-point loop stalled {now - beats.loop_s:.2f} s"
        if beats.planner_busy_since_s is not None and now - beats.planner_busy_since_s > bound:
            return f"planner stalled {now - beats.planner_busy_since_s:.2f} s"
        if beats.last_send_s is not None and now - beats.last_send_s > bound:
            return f"set-point sender stalled {now - beats.last_send_s:.2f} s"
        return None

    def _run(self) -> None:
        while not self._stop.wait(self.bound_s / 5):
            try:
                beats = self._read()
                stalled = self.check(beats, clock.now())
                if stalled is None:
                    if not beats.streaming:
                        self._armed = True
                    continue
                if not self._armed:
                    continue
                self._armed = False
                self.fired.append(stalled)
                sent = self._hold()
                self._log("watchdog.fired", level="error", reason=stalled, hold="sent" if sent else "not sent")
                self._fire(stalled)
            except Exception as exc:  # the watchdog must outlive any bug of ours
                self._log("watchdog.error", level="error", error=repr(exc))
