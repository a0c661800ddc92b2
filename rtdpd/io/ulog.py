"""PX4's own log (ULog) for a flight plot: its battery power and velocity, on PX4's boot clock.

pyulog is an optional extra (``pip install 'rtdpd[ulog]'``), imported only here. A ULog's
timestamps are microseconds since PX4 booted; the flight log's ``autopilot_time_s`` is the
same clock (see :class:`rtdpd.io.flightlog.AutopilotClock`), which is how the two line up;
a flight log without it lines up by its ``utc`` column when the ULog has GPS time.
"""

from __future__ import annotations

import contextlib
import io
import os
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from rtdpd import files
from rtdpd.errors import FileRefused, FlightLogError, ULogExhausted

#: The largest ULog read: PX4's default logging profile writes a few hundred KB per minute, so
#: hours of flight; a larger file is refused before it is read.
MAX_ULOG_BYTES = 256 * 1024 * 1024
_TOPICS = ("battery_status", "vehicle_local_position", "vehicle_gps_position")


@dataclass(frozen=True)
class UlogOverlay:
    """What PX4's own ULog adds to a flight plot, on PX4's boot clock (s): battery power
    (voltage × current; empty when PX4 logged no current) and horizontal speed."""

    power_t_s: np.ndarray
    power_w: np.ndarray
    speed_t_s: np.ndarray
    speed_mps: np.ndarray
    name: str = "ULog"
    utc_minus_boot_s: float | None = None  # from vehicle_gps_position's time_utc_usec, if PX4 had a fix


def read_ulog(path: str | Path) -> UlogOverlay:
    """``battery_status`` (voltage_v × current_a, samples with an unknown current dropped) and
    ``vehicle_local_position`` (hypot(vx, vy)) of a ULog file."""
    try:
        from pyulog import ULog
    except ImportError as exc:
        raise FlightLogError("reading a ULog needs pyulog: pip install 'rtdpd[ulog]'") from exc
    fh = _Budget(files.open_regular(path, MAX_ULOG_BYTES, "a ULog"))
    try:
        with fh, contextlib.redirect_stdout(io.StringIO()):  # pyulog prints its warnings
            ulog = ULog(fh, list(_TOPICS))
    except ULogExhausted as exc:
        raise FileRefused(path, "(file)", f"not a readable ULog: {exc}") from exc
    except OSError as exc:
        raise FileRefused(path, "(file)", f"cannot read: {exc.strerror or exc}") from exc
    except Exception as exc:  # pyulog raises plain exceptions (and numpy's) on a file that is not a ULog
        raise FileRefused(path, "(file)", f"not a readable ULog: {_first_line(exc)}") from exc
    try:
        return _overlay(path, ulog)
    except (ValueError, TypeError, KeyError, IndexError) as exc:  # fields of the wrong shape or type
        raise FileRefused(path, "(file)", f"not a usable ULog: {_first_line(exc)}") from exc


class _Budget:
    """The ULog file as pyulog reads it, with a budget: on a corrupt file its search for the
    next sync marker can seek back and read the same bytes over and over. Reading more than
    four times the file, or in more reads than messages of 16 bytes would need (a file of
    empty messages), ends the parse, so the time is bounded by the file's size."""

    def __init__(self, fh: IO[bytes]) -> None:
        self._fh = fh
        size = os.fstat(fh.fileno()).st_size
        self._bytes_left = 4 * size + 1_000_000
        self._calls_left = size // 8 + 10_000  # two reads a message; PX4's average far above 16 bytes

    def read(self, n: int = -1) -> bytes:
        self._calls_left -= 1
        data = self._fh.read(n)
        self._bytes_left -= len(data)
        if self._bytes_left < 0 or self._calls_left < 0:
            raise ULogExhausted("corrupt: its messages cannot be read in one pass (empty or repeating)")
        return data

    def __getattr__(self, name: str) -> Any:  # seek, tell, close, ...
        return getattr(self._fh, name)

    def __enter__(self) -> _Budget:
        return self

    def __exit__(self, *exc: object) -> None:
        self._fh.close()


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return (text[0] if text else type(exc).__name__)[:200]


def _overlay(path: str | Path, ulog: Any) -> UlogOverlay:
    topics = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    empty = np.array([], dtype=float)
    power_t, power = empty, empty
    bat = topics.get("battery_status")
    if bat is not None and "current_a" in bat:
        volts = bat.get("voltage_v", bat.get("voltage_filtered_v"))
        if volts is not None:
            amps = np.asarray(bat["current_a"], dtype=float)
            ok = np.isfinite(amps) & (amps >= 0)
            power_t = np.asarray(bat["timestamp"], dtype=float)[ok] * 1e-6
            power = (np.asarray(volts, dtype=float) * amps)[ok]
    speed_t, speed = empty, empty
    pos = topics.get("vehicle_local_position")
    if pos is not None and "vx" in pos and "vy" in pos:
        speed_t = np.asarray(pos["timestamp"], dtype=float) * 1e-6
        speed = np.hypot(np.asarray(pos["vx"], dtype=float), np.asarray(pos["vy"], dtype=float))
    utc_minus_boot = None
    gps = topics.get("vehicle_gps_position")
    if gps is not None and "time_utc_usec" in gps:
        utc = np.asarray(gps["time_utc_usec"], dtype=float)
        ok = utc > 0  # 0 until the receiver knows the time
        if ok.any():
            utc_minus_boot = float(np.median(utc[ok] - np.asarray(gps["timestamp"], dtype=float)[ok])) * 1e-6
    if not power_t.size and not speed_t.size:
        raise FileRefused(path, "(file)", "has neither battery_status nor vehicle_local_position to overlay")
    return UlogOverlay(power_t, power, speed_t, speed, Path(path).name, utc_minus_boot)
