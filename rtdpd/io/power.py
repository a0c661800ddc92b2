"""Battery / power sensors: one small interface, one backend per source (``power.backend``):

* ``mavlink`` — the autopilot's BATTERY_STATUS through MAVSDK (voltage, current, remaining %);
* ``serial`` — a separate sensor printing one reading per line (``power.line_format``,
  e.g. ``{voltage},{current}``), read in a thread and reopened after an unplug;
* ``virtual`` — readings a test feeds (or a constant), which can go silent, for daemon tests;
* ``none`` — nothing measured; the flight summary then uses the model's prediction.

A current reported as unknown (negative, as PX4 SITL's -1, or NaN) is *missing*: it yields
no power and no energy, never a negative one. ``latest`` is the newest reading whatever its
age; ``fresh()`` is it only while younger than ``stale_after_s``, and ``health()`` turns false
once the sensor has been silent that long, so a dead sensor cannot pass for a steady one.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
import re
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rtdpd import clock
from rtdpd.config import PowerConfig
from rtdpd.errors import PowerSensorError
from rtdpd.io.device import Device, DeviceHealth
from rtdpd.mission.trapezoid import trapezoid_j

__all__ = [
    "DeviceHealth",
    "EnergyCounter",
    "MavlinkPower",
    "NoPower",
    "PowerSample",
    "PowerSensor",
    "PowerSensorError",
    "SerialPower",
    "VirtualPower",
    "clean",
    "line_parser",
    "open_power",
]

_NUMBER = r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|nan|NaN)"

# Two readings of a 0.5 Hz stream (the test vehicle's BATTERY_STATUS rate) may be missed
# before a sensor counts as silent.
STALE_AFTER_S = 5.0


@dataclass(frozen=True)
class PowerSample:
    t_s: float  # monotonic
    voltage_v: float | None
    current_a: float | None
    remaining_pct: float | None = None  # state of charge, 0..100

    @property
    def power_w(self) -> float | None:
        if self.voltage_v is None or self.current_a is None:
            return None
        return self.voltage_v * self.current_a

    def age_s(self, now: float | None = None) -> float:
        return (clock.now() if now is None else now) - self.t_s


def clean(voltage: float | None, current: float | None, t_s: float, remaining_pct: float | None = None) -> PowerSample:
    """A sample with unknown values (NaN, negative current, non-positive voltage, a remaining
    percentage outside 0..100 such as MAVLink's -1) as None."""
    v = voltage if voltage is not None and math.isfinite(voltage) and voltage > 0 else None
    i = current if current is not None and math.isfinite(current) and current >= 0 else None
    r = remaining_pct if remaining_pct is not None and math.isfinite(remaining_pct) else None
    return PowerSample(t_s, v, i, r if r is not None and 0.0 <= r <= 100.0 else None)


def line_parser(fmt: str) -> Callable[[str], tuple[float, float]]:
    """``{voltage},{current}``-style format → a parser of one line; errors quote the line."""
    if "{voltage}" not in fmt or "{current}" not in fmt:
        raise PowerSensorError(f"power.line_format must contain {{voltage}} and {{current}}, got {fmt!r}")
    parts = re.split(r"(\{voltage\}|\{current\}|\{_\})", fmt)
    pattern, names = "", []
    for part in parts:
        if part in ("{voltage}", "{current}"):
            pattern += _NUMBER
            names.append(part[1:-1])
        elif part == "{_}":
            pattern += r"\S*"
        else:  # literal text; any run of blanks matches any run of blanks
            pattern += re.sub(r"(\\s\*)+", r"\\s*", "".join(r"\s*" if ch.isspace() else re.escape(ch) for ch in part))
    regex = re.compile(r"^\s*" + pattern + r"\s*$")

    def parse(line: str) -> tuple[float, float]:
        m = regex.match(line)
        if not m:
            raise PowerSensorError(f"power sensor line {line!r} does not match power.line_format {fmt!r}")
        values = dict(zip(names, (float(g) for g in m.groups()), strict=True))
        return values["voltage"], values["current"]

    return parse


class EnergyCounter:
    """Trapezoidal energy over valid samples; gaps over ``max_gap_s`` are not bridged."""

    def __init__(self, max_gap_s: float = 2.0) -> None:
        self.max_gap_s = max_gap_s
        self.energy_j = 0.0
        self.covered_s = 0.0
        self._last: PowerSample | None = None

    def add(self, sample: PowerSample) -> None:
        p = sample.power_w
        if p is None:
            self._last = None
            return
        last = self._last
        if last is not None and last.power_w is not None:
            dt = sample.t_s - last.t_s
            step = trapezoid_j(last.power_w, p, dt, self.max_gap_s)
            if step is not None:
                self.energy_j += step
                self.covered_s += dt
        self._last = sample


class PowerSensor(Device):
    """The interface the daemon uses: ``await open()`` (or ``start()``), ``latest``,
    ``fresh()``, ``health()``, ``await close()``. Readings may arrive from another thread;
    ``latest`` is replaced whole, never modified, so any thread may read it."""

    def __init__(self, device: str, *, stale_after_s: float | None = STALE_AFTER_S, ok: bool = False) -> None:
        super().__init__(device, ok=ok)
        self.stale_after_s = stale_after_s
        self._latest: PowerSample | None = None

    @property
    def latest(self) -> PowerSample | None:
        """The newest reading, however old (``fresh()`` for one that is not stale)."""
        return self._latest

    def fresh(self, now: float | None = None) -> PowerSample | None:
        sample = self.latest
        if sample is None or self.stale_after_s is None or sample.age_s(now) <= self.stale_after_s:
            return sample
        return None

    def _reading(self, sample: PowerSample) -> None:
        self._latest = sample
        self._health.succeeded(sample.t_s)

    def health(self, now: float | None = None) -> DeviceHealth:
        h = super().health()
        last = h.last_ok_at_s
        if not h.ok or self.stale_after_s is None or last is None:
            return h
        now = clock.now() if now is None else now
        if now - last <= self.stale_after_s:
            return h
        return dataclasses.replace(
            h, ok=False, error=f"{self.device}: no reading for {now - last:.1f} s", error_at_s=last + self.stale_after_s
        )

    async def start(self) -> None:
        """Begin reading without checking anything first (never raises; see ``health()``)."""
        await self.open()


class MavlinkPower(PowerSensor):
    """BATTERY_STATUS from the autopilot, as MAVSDK's battery telemetry. MAVSDK 4.x gives
    ``remaining_percent`` on a 0..100 scale (1.x gave 0..1) and -1 when PX4 does not know."""

    backend = "mavlink"

    def __init__(self, telemetry: Any, rate_hz: float, *, stale_after_s: float | None = STALE_AFTER_S) -> None:
        super().__init__("power sensor mavlink (BATTERY_STATUS)", stale_after_s=stale_after_s)
        self._tel = telemetry
        self._rate_hz = rate_hz
        self._task: asyncio.Task[None] | None = None

    async def open(self) -> None:
        """Ask for the configured rate and follow the stream; nothing to check beyond the link."""
        if self._task is not None:
            return
        with contextlib.suppress(Exception):  # PX4 may refuse a higher rate; the default still streams
            await self._tel.set_rate_battery(self._rate_hz)
        self._task = asyncio.create_task(self._follow(), name="power-mavlink")

    async def _follow(self) -> None:
        try:
            async for b in self._tel.subscribe_battery():
                self._reading(clean(b.voltage_v, b.current_battery_a, clock.now(), b.remaining_percent))
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # MAVSDK's errors are not ours: record, the daemon shows health
            self._health.failed(f"{self.device}: battery telemetry failed: {exc}")
            return
        self._health.failed(f"{self.device}: battery telemetry stream ended")

    async def close(self) -> None:
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task


class SerialPower(PowerSensor):
    """A serial power sensor, read line by line in a worker thread that reopens the port
    after an unplug. ``bad_lines`` counts lines that did not parse; ``last_error`` quotes the
    last one (or the port's failure)."""

    backend = "serial"

    def __init__(
        self, cfg: PowerConfig, serial_factory: Any = None, *, stale_after_s: float | None = STALE_AFTER_S
    ) -> None:
        if not cfg.port:
            raise PowerSensorError("power.port must name the serial device for the serial power backend")
        super().__init__(f"power sensor serial {cfg.port}", stale_after_s=stale_after_s)
        self.cfg = cfg
        self._parse = line_parser(cfg.line_format)
        self._factory = serial_factory
        self.bad_lines = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def last_error(self) -> str | None:
        return self.health().error

    def _open_port(self) -> Any:
        if self._factory is not None:
            return self._factory(self.cfg)
        import serial

        return serial.Serial(self.cfg.port, self.cfg.baudrate, timeout=0.5)

    async def open(self) -> None:
        """Open the port now (PowerSensorError if it cannot be), then read it in a thread."""
        if self._thread is not None:
            return
        try:
            port = await asyncio.to_thread(self._open_port)
        except Exception as exc:  # pyserial raises SerialException (an OSError) or ValueError
            message = f"cannot open power sensor {self.cfg.port}: {exc}; is it plugged in (power.port)?"
            self._health.failed(message)
            raise PowerSensorError(message) from exc
        self._spawn(port)

    async def start(self) -> None:
        if self._thread is None:
            self._spawn(None)

    def _spawn(self, port: Any) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._read, args=(port,), name="power-serial", daemon=True)
        self._thread.start()

    def _read(self, port: Any) -> None:
        while not self._stop.is_set():
            if port is None:
                try:
                    port = self._open_port()
                except Exception as exc:
                    self._health.failed(f"cannot open power sensor {self.cfg.port}: {exc}")
                    self._stop.wait(1.0)
                    continue
            try:
                raw = port.readline()
            except Exception as exc:
                self._health.failed(f"power sensor {self.cfg.port} failed ({exc}); reopening")
                with contextlib.suppress(Exception):
                    port.close()
                port = None
                continue
            line = raw.decode(errors="replace").strip()
            if not line:
                continue
            try:
                v, i = self._parse(line)
            except PowerSensorError as exc:
                self.bad_lines += 1
                self._health.failed(str(exc))
                continue
            self._reading(clean(v, i, clock.now()))
        if port is not None:
            with contextlib.suppress(Exception):
                port.close()

    async def close(self) -> None:
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            await asyncio.to_thread(thread.join, 2.0)


class VirtualPower(PowerSensor):
    """A power sensor in memory (``power.backend: virtual``), for daemon tests.

    ``feed(voltage, current, remaining_pct)`` delivers one reading; ``constant(...)`` (or the
    constructor's values) makes every look at ``latest`` a fresh reading of those values.
    ``go_silent()`` stops all deliveries (fed ones are dropped) so the last reading ages and
    goes stale; ``resume()`` restarts them. ``fail(error)`` records a sensor error as a bad
    line would.
    """

    backend = "virtual"

    def __init__(
        self,
        cfg: PowerConfig | None = None,
        *,
        voltage_v: float | None = None,
        current_a: float | None = None,
        remaining_pct: float | None = None,
        stale_after_s: float | None = STALE_AFTER_S,
    ) -> None:
        super().__init__("power sensor virtual", stale_after_s=stale_after_s)
        self.cfg = cfg
        self.silent = False
        self.readings = 0
        self._constant: tuple[float | None, float | None, float | None] | None = None
        if voltage_v is not None or current_a is not None:
            self.constant(voltage_v, current_a, remaining_pct)

    def feed(
        self,
        voltage_v: float | None,
        current_a: float | None,
        remaining_pct: float | None = None,
        *,
        t_s: float | None = None,
    ) -> PowerSample | None:
        """Deliver one reading (at ``t_s``, default now); None when silent. Ends constant mode."""
        self._constant = None
        return self._deliver(voltage_v, current_a, remaining_pct, t_s)

    def constant(self, voltage_v: float | None, current_a: float | None, remaining_pct: float | None = None) -> None:
        self._constant = (voltage_v, current_a, remaining_pct)

    def go_silent(self) -> None:
        self.silent = True

    def resume(self) -> None:
        self.silent = False

    def fail(self, error: str) -> None:
        self._health.failed(f"{self.device}: {error}")

    def _deliver(
        self, voltage_v: float | None, current_a: float | None, remaining_pct: float | None, t_s: float | None
    ) -> PowerSample | None:
        if self.silent:
            return None
        sample = clean(voltage_v, current_a, clock.now() if t_s is None else t_s, remaining_pct)
        self.readings += 1
        self._reading(sample)
        return sample

    @property
    def latest(self) -> PowerSample | None:
        if self._constant is not None:
            self._deliver(*self._constant, None)
        return self._latest

    async def open(self) -> None:
        return None

    async def close(self) -> None:
        return None


class NoPower(PowerSensor):
    """``power.backend: none``: nothing measured, never stale, always healthy."""

    backend = "none"

    def __init__(self) -> None:
        super().__init__("power sensor none", stale_after_s=None, ok=True)

    async def open(self) -> None:
        return None

    async def close(self) -> None:
        return None


def open_power(cfg: PowerConfig, telemetry: Any = None) -> PowerSensor:
    """The backend ``cfg.backend`` names (``telemetry``: MAVSDK's, for ``mavlink``), not yet
    opened: ``await sensor.open()`` checks it, ``await sensor.start()`` just starts it."""
    if cfg.backend == "mavlink":
        if telemetry is None:
            raise PowerSensorError("the mavlink power backend needs a connected vehicle")
        return MavlinkPower(telemetry, cfg.battery_rate_hz)
    if cfg.backend == "serial":
        return SerialPower(cfg)
    if cfg.backend == "virtual":
        return VirtualPower(cfg)
    return NoPower()
