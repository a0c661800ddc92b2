"""A flight log whose file or directory is removed while it is written (``rm -r`` of the log
directory, an unmounted card): writes to the open descriptor go on without an error and the
rows would vanish at close. :func:`check_place` runs on the writer's thread before each row."""

from __future__ import annotations

import contextlib
import math
import os
import stat
from typing import TYPE_CHECKING, Any

from rtdpd import clock

if TYPE_CHECKING:
    from rtdpd.io.flightlog import FlightLog


def _at(t_s: float | None) -> str:
    return f" (noticed at t {t_s:.1f} s)" if t_s is not None and math.isfinite(t_s) else ""


def check_place(log: FlightLog, t_s: Any = None) -> None:
    """Before each row: is the file still where it was made? A removed file (or directory)
    takes writes without an error, and its rows would vanish at close; so it is noticed at
    the next row (at the log's rate: within a second of flight time), the directory made
    again and the rows so far copied back from the still-open descriptor, and reported."""
    try:
        info = os.fstat(log._fh.fileno())
    except (AttributeError, OSError, ValueError):
        return  # a test's file object, or closed
    if not stat.S_ISREG(info.st_mode):
        return  # a device or pipe given by a test: nothing to lose
    try:
        here = os.stat(log.path)
        moved = info.st_nlink == 0 or (here.st_ino, here.st_dev) != (info.st_ino, info.st_dev)
    except OSError:
        moved = True
    if not moved:
        return
    if log._gone and clock.now() < log._place_retry_at:
        return
    first = not log._gone
    if first:
        log.removed_at_s = t_s if isinstance(t_s, (int, float)) else None
    try:
        restored = _put_back(log)
    except OSError as exc:
        log._gone, log._place_retry_at = True, clock.now() + log._retry_after_s
        text = (
            f"the flight log {log.path} was removed{_at(log.removed_at_s)} and cannot be made again: "
            f"{exc.strerror or exc}; rows go on into the removed file and are lost at close unless "
            f"{log.dir} comes back"
        )
        with log._lock:
            log.error = text
        if first:
            log._report(text)
        return
    log._gone = False
    text = (
        f"the flight log {log.path} was removed{_at(log.removed_at_s)}; made {log.dir} again and "
        f"{'copied the ' + str(restored) + ' rows so far back' if restored is not None else 'started it afresh'}"
    )
    with log._lock:
        log.error = text
    log._report(text)

def _put_back(log: FlightLog) -> int | None:
    """The directory and the file made again, the old contents copied from the open
    descriptor; the rows restored (None when they could not be read back: counted lost)."""
    log.dir.mkdir(parents=True, exist_ok=True)
    old = log._fh
    new = log._opener(log.path, "xb", buffering=0)
    restored: int | None = log.rows_written
    try:
        with open(f"/proc/self/fd/{old.fileno()}", "rb") as src:  # a removed file is still readable here
            while chunk := src.read(1 << 20):
                new.write(chunk)
    except OSError:
        restored = None
        log._good, log._header_done, log._torn = 0, False, False
        with log._lock:
            log.rows_lost += log.rows_written
            log.rows_written = 0
    log._fh = new
    with contextlib.suppress(OSError, ValueError):
        old.close()
    return restored

