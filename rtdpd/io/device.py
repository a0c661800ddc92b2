"""What every hardware backend beside the autopilot shares: a health record and a small base.

In the manner of python-can's ``BusABC``, a device kind (gripper, power sensor) is one abstract
class with one subclass per backend, chosen by configuration; this module holds what they all
have in common. A backend is constructed without touching the hardware, ``await open()``
checks it (raising a :class:`~rtdpd.errors.DeviceError` child a pilot can act on), and
``await close()`` may be called any number of times.

Health is kept apart from the exceptions: a reader thread that meets a bad line or an unplug
has no caller to raise to, so it records the error here and the daemon shows it in its status.
"""

from __future__ import annotations

import abc
import threading
import time
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Self


@dataclass(frozen=True)
class DeviceHealth:
    """One device's health at one moment; times are :func:`time.monotonic` seconds.

    ``ok`` is true when the last thing heard from the device was good; it is false until the
    first success (a device never checked is not known to work) and after any error, which
    ``error`` quotes and ``error_at_s`` dates. ``last_ok_at_s`` is the last success.
    """

    device: str
    ok: bool
    error: str | None = None
    error_at_s: float | None = None
    last_ok_at_s: float | None = None

    def as_dict(self, now: float | None = None) -> dict[str, Any]:
        """JSON-ready, with ages instead of monotonic times (which mean nothing to a reader)."""
        now = time.monotonic() if now is None else now

        def age(t: float | None) -> float | None:
            return None if t is None else round(max(0.0, now - t), 3)

        return {
            "device": self.device,
            "ok": self.ok,
            "error": self.error,
            "error_age_s": age(self.error_at_s),
            "last_ok_age_s": age(self.last_ok_at_s),
        }


class HealthRecord:
    """The mutable, thread-safe record behind :class:`DeviceHealth` snapshots."""

    def __init__(self, device: str, *, ok: bool = False) -> None:
        self._lock = threading.Lock()
        self._health = DeviceHealth(device, ok, last_ok_at_s=time.monotonic() if ok else None)

    def succeeded(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        with self._lock:
            h = self._health
            self._health = DeviceHealth(h.device, True, h.error, h.error_at_s, now)

    def failed(self, error: str, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        with self._lock:
            h = self._health
            self._health = DeviceHealth(h.device, False, error, now, h.last_ok_at_s)

    def snapshot(self) -> DeviceHealth:
        with self._lock:
            return self._health


class Device(abc.ABC):
    """Base of every backend: a name for messages, a health record, open/close, ``async with``."""

    #: ``gripper.backend`` / ``power.backend`` value this class implements.
    backend: str = "?"

    def __init__(self, device: str, *, ok: bool = False) -> None:
        self.device = device  # e.g. "gripper serial /dev/ttyACM0", as python-can's channel_info
        self._health = HealthRecord(device, ok=ok)

    def __str__(self) -> str:
        return self.device

    def health(self) -> DeviceHealth:
        """Is the device working, and if not, what went wrong and when."""
        return self._health.snapshot()

    @abc.abstractmethod
    async def open(self) -> Any:
        """Reach the device and check it answers; raises a DeviceError child saying what to fix."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Release the device; safe to call more than once and after a failed open."""

    async def __aenter__(self) -> Self:
        await self.open()
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.close()
