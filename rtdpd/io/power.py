"""Battery / power sensors, one small backend per source (``power.backend``):

* ``mavlink`` — the autopilot's BATTERY_STATUS through MAVSDK (voltage, current);
* ``serial`` — a separate sensor printing one reading per line (``power.line_format``,
  e.g. ``{voltage},{current}``), read in a thread and reopened after an unplug;
* ``none`` — nothing measured; the flight summary then uses the model's prediction.

A current reported as unknown (negative, as PX4 SITL's -1, or NaN) is *missing*: it yields
no power and no energy, never a negative one.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rtdpd.config import PowerConfig
from rtdpd.errors import PowerSensorError

_NUMBER = r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|nan|NaN)"


@dataclass(frozen=True)
class PowerSample:
    t_s: float  # monotonic
    voltage_v: float | None
    current_a: float | None

    @property
    def power_w(self) -> float | None:
        if self.voltage_v is None or self.current_a is None:
            return None
        return self.voltage_v * self.current_a


def clean(voltage: float | None, current: float | None, t_s: float) -> PowerSample:
    """A sample with unknown values (NaN, negative current, non-positive voltage) as None."""
    v = voltage if voltage is not None and math.isfinite(voltage) and voltage > 0 else None
    i = current if current is not None and math.isfinite(current) and current >= 0 else None
    return PowerSample(t_s, v, i)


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
            if 0 < dt <= self.max_gap_s:
                self.energy_j += 0.5 * (p + last.power_w) * dt
                self.covered_s += dt
        self._last = sample


class MavlinkPower:
    """BATTERY_STATUS from the autopilot, as MAVSDK's battery telemetry."""

    def __init__(self, telemetry: Any, rate_hz: float) -> None:
        self._tel = telemetry
        self._rate_hz = rate_hz
        self.latest: PowerSample | None = None
        self._task: asyncio.Task[None] | None = None

    async def start(self) -> None:
        with contextlib.suppress(Exception):  # PX4 may refuse a higher rate; the default still streams
            await self._tel.set_rate_battery(self._rate_hz)
        self._task = asyncio.create_task(self._follow(), name="power-mavlink")

    async def _follow(self) -> None:
        async for b in self._tel.subscribe_battery():
            self.latest = clean(b.voltage_v, b.current_battery_a, time.monotonic())

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task


class SerialPower:
    """A serial power sensor, read line by line in a worker thread."""

    def __init__(self, cfg: PowerConfig, serial_factory: Any = None) -> None:
        if not cfg.port:
            raise PowerSensorError("power.port must name the serial device for the serial power backend")
        self.cfg = cfg
        self._parse = line_parser(cfg.line_format)
        self._factory = serial_factory
        self.latest: PowerSample | None = None
        self.bad_lines = 0
        self.last_error: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    async def start(self) -> None:
        self._thread = threading.Thread(target=self._read, name="power-serial", daemon=True)
        self._thread.start()

    def _open(self) -> Any:
        if self._factory is not None:
            return self._factory(self.cfg)
        import serial

        return serial.Serial(self.cfg.port, self.cfg.baudrate, timeout=0.5)

    def _read(self) -> None:
        port = None
        while not self._stop.is_set():
            if port is None:
                try:
                    port = self._open()
                except Exception as exc:
                    self.last_error = f"cannot open power sensor {self.cfg.port}: {exc}"
                    self._stop.wait(1.0)
                    continue
            try:
                raw = port.readline()
            except Exception as exc:
                self.last_error = f"power sensor {self.cfg.port} failed ({exc}); reopening"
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
                self.last_error = str(exc)
                continue
            self.latest = clean(v, i, time.monotonic())
        if port is not None:
            with contextlib.suppress(Exception):
                port.close()

    async def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            await asyncio.to_thread(self._thread.join, 2.0)


class NoPower:
    latest: PowerSample | None = None

    async def start(self) -> None:
        return None

    async def close(self) -> None:
        return None


def open_power(cfg: PowerConfig, telemetry: Any = None) -> MavlinkPower | SerialPower | NoPower:
    if cfg.backend == "mavlink":
        if telemetry is None:
            raise PowerSensorError("the mavlink power backend needs a connected vehicle")
        return MavlinkPower(telemetry, cfg.battery_rate_hz)
    if cfg.backend == "serial":
        return SerialPower(cfg)
    return NoPower()
