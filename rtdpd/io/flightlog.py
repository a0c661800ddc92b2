"""One flight, one CSV file and one JSON summary.

Rows are handed to a thread of their own, which writes each as one unbuffered ``write(2)``:
the set-point loop never waits on the disk, and a crash or SIGKILL loses at most the rows
still queued, never one already written — the kernel has it. ``os.fsync`` runs only at
close: on an SD card it takes from milliseconds to seconds and wears the flash, and a process
crash cannot lose what the kernel holds; only a power cut can, and the kernel writes dirty
pages back within about 30 s anyway (``vm.dirty_expire_centisecs``). The summary is written
to a temporary file, fsynced and renamed, so it is either whole or absent.

A failing disk (full, read-only, unplugged) never raises into the caller and never stops the
flight: rows that cannot be written are counted (``rows_lost``), the first failure of each
episode is reported through ``on_error``, and the summary says how many rows were lost.
Unknown values (current reported as -1 or NaN, say) are written as empty cells, never as
numbers.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import io
import itertools
import json
import math
import os
import queue
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from rtdpd import clock
from rtdpd.errors import FlightLogError

COLUMNS: tuple[str, ...] = (
    "t_s",
    "phase",
    "north_m",
    "east_m",
    "down_m",
    "v_north_mps",
    "v_east_mps",
    "v_down_mps",
    "sp_north_mps",
    "sp_east_mps",
    "sp_down_mps",
    "voltage_v",
    "current_a",
    "power_w",
    "energy_j",
    "predicted_power_w",
    "predicted_energy_j",
    "lambda",
    "decision_mps",
    "sweep_ms",
    "event",
    "battery_pct",
    "utc",
    "autopilot_time_s",
    "leg",
)
"""Columns in file order. New ones are appended, so older logs (fewer columns) still read;
``read_flight_log`` gives a missing column as all None. ``t_s`` counts from the mission's
acceptance (take-off and landing included); ``utc`` is ISO 8601 with milliseconds; and
``autopilot_time_s`` is PX4's boot clock (the time base of its ULog), see :class:`AutopilotClock`;
``leg`` is ``outbound`` or ``return`` (``--return``) from the transport on, empty during take-off."""


def utc_iso(epoch_s: float | None = None) -> str:
    """``2026-12-15T06:25:20.411Z``: the UTC column's format (ISO 8601, milliseconds, Z)."""
    t = time.time() if epoch_s is None else epoch_s
    ms = round(t * 1000.0)
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(ms // 1000)) + f".{ms % 1000:03d}Z"


class AutopilotClock:
    """This computer's monotonic clock mapped onto the autopilot's boot clock, so that a flight
    log lines up with PX4's own ULog (whose timestamps are that boot clock).

    MAVSDK's NED position carries no time, so the clock is learnt from a message PX4 stamps:
    ATTITUDE's ``time_boot_ms`` (MAVSDK's ``attitude_euler.timestamp_us``). Each one received
    gives ``received − boot``, the true offset plus that message's link delay; the smallest
    seen is the best estimate (the least-delayed message). A boot time that runs backwards
    (PX4 rebooted) starts over. Written from MAVSDK's thread, read from the loop: one tuple,
    replaced whole.
    """

    REBOOT_S = 1.0  # an offset this much above the best one means PX4's boot clock restarted

    def __init__(self) -> None:
        self._best: tuple[float, float] | None = None  # (offset = monotonic − boot, last boot seen)

    def observe(self, boot_s: float, received_s: float | None = None) -> None:
        if not math.isfinite(boot_s) or boot_s <= 0:
            return  # 0: the autopilot did not stamp the message
        offset = (clock.now() if received_s is None else received_s) - boot_s
        best = self._best
        if best is None or boot_s < best[1] - self.REBOOT_S or offset < best[0]:
            self._best = (offset, boot_s)
        else:
            self._best = (best[0], boot_s)

    def on_attitude(self, euler: Any, _user_data: Any = None) -> None:
        """MAVSDK ``subscribe_attitude_euler`` callback (``timestamp_us`` from ATTITUDE)."""
        with contextlib.suppress(Exception):
            self.observe(float(euler.timestamp_us) * 1e-6)

    def boot_s(self, monotonic_s: float | None = None) -> float | None:
        """The autopilot's boot time (s) at a monotonic instant; None until a stamped message came."""
        best = self._best
        if best is None:
            return None
        return (clock.now() if monotonic_s is None else monotonic_s) - best[0]


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if not math.isfinite(value) else f"{value:.6g}"
    return str(value)


Opener = Callable[..., Any]
OnError = Callable[[str], None]

_HEADER = object()  # queue item: write the header line
_STOP = object()  # queue item: the writer's last
_NAME_ATTEMPTS = 100
_DISK_FULL = (errno.ENOSPC, errno.EDQUOT)


class FlightLog:
    """Append-only CSV of one flight, written by a background thread; see the module docstring.

    ``on_error(message)`` is called from the writer thread when writing starts to fail — once
    per failure episode, not per row. While it fails, rows are dropped and counted, and a write
    is retried at most every ``retry_after_s``; the first one that succeeds ends the episode
    silently (``failing`` turns false, ``rows_lost`` keeps the count) and a later failure starts
    a new one, reported again. If the writer is stuck (a hung disk) and ``MAX_QUEUED_ROWS``
    pile up, ``write()`` drops rows and reports that episode from its caller's thread. Either
    way the callback must be thread-safe (``loop.call_soon_threadsafe``) and quick; what it
    raises is ignored.

    ``rows`` (handed to ``write``), ``rows_written``, ``rows_lost``, ``failing`` and ``error``
    (the latest failure's text, kept after a recovery) may be read from any thread; after
    ``close()``, ``rows == rows_written + rows_lost``. ``summary_error`` says why the last
    ``close()`` could not write the summary (None when it could).

    ``opener`` replaces :func:`open` for the CSV (tests): it is called as
    ``opener(path, "xb", buffering=0)`` and must return an unbuffered binary file object.
    """

    MAX_QUEUED_ROWS = 4096  # ~8 MB of rows; minutes of flight at the daemon's row rate

    def __init__(
        self,
        directory: str | Path,
        name: str,
        *,
        on_error: OnError | None = None,
        opener: Opener | None = None,
        retry_after_s: float = 1.0,
    ) -> None:
        self.dir = Path(directory)
        self._on_error = on_error
        self._retry_after_s = retry_after_s
        self._opener = opener or open
        self._fh, self.name = self._create(name, self._opener)
        self.path = self.dir / f"{self.name}.csv"
        self.summary_path = self.dir / f"{self.name}.json"
        self.rows = 0
        self.rows_written = 0
        self.rows_lost = 0
        self.failing = False
        self.error: str | None = None
        self.summary_error: str | None = None
        self._lock = threading.Lock()
        self._buf = io.StringIO()
        self._csv = csv.writer(self._buf)
        self._header = self._encode(COLUMNS)
        self._header_done = False
        self._torn = False  # the file ends in a partial line that could not be cut off
        self._good = 0  # bytes of whole lines in the file
        self._retry_at = 0.0
        self._closing = False
        self._abandoned = False  # close() gave up on a stuck writer and counted its rows lost
        self.removed_at_s: float | None = None  # the row time (t_s) the removal was noticed at
        self._gone = False  # the file (or its directory) is gone and could not be put back yet
        self._place_retry_at = 0.0
        self._queue: queue.Queue[Any] = queue.Queue(self.MAX_QUEUED_ROWS + 2)
        self._queue.put_nowait(_HEADER)
        self._thread = threading.Thread(target=self._drain, name=f"flightlog-{self.name}", daemon=True)
        self._thread.start()

    def _create(self, name: str, opener: Opener) -> tuple[Any, str]:
        """Open ``name.csv`` exclusively; if a flight already has that name, try ``name-1``, ..."""
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            for k in range(_NAME_ATTEMPTS):
                candidate = name if k == 0 else f"{name}-{k}"
                if (self.dir / f"{candidate}.json").exists():
                    continue  # an old summary whose CSV is gone: do not overwrite it
                try:
                    return opener(self.dir / f"{candidate}.csv", "xb", buffering=0), candidate
                except FileExistsError:
                    continue
        except OSError as exc:
            raise FlightLogError(f"cannot create the flight log in {self.dir}: {exc.strerror or exc}") from exc
        raise FlightLogError(f"cannot create the flight log in {self.dir}: {_NAME_ATTEMPTS} files named {name}* exist")

    def _encode(self, values: Any) -> bytes:
        self._buf.seek(0)
        self._buf.truncate()
        self._csv.writerow(values)
        return self._buf.getvalue().encode("utf-8")

    # ------------------------------------------------------------------ writer thread

    def _drain(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            if self._abandoned:  # close() gave up on us while we hung: end quietly
                with contextlib.suppress(OSError, ValueError):
                    self._fh.close()
                return
            try:
                if item is _HEADER:
                    self._append(b"", is_row=False)
                else:
                    self._check_place(item[0])
                    self._append(self._encode([_cell(v) for v in item]), is_row=True)
            except Exception as exc:  # a row that cannot be formatted must not kill the writer
                self._lost(item is not _HEADER)
                self.error = f"a flight-log row could not be written: {exc}"

    def _append(self, line: bytes, *, is_row: bool) -> None:
        if self.failing and clock.now() < self._retry_at:
            self._lost(is_row)
            return
        prefix = b"\r\n" if self._torn else b""
        header_end = len(prefix) + (0 if self._header_done else len(self._header))
        payload = prefix + (b"" if self._header_done else self._header) + line
        written = 0
        try:
            while written < len(payload):
                n = self._fh.write(payload[written:])
                if not n:
                    raise OSError(errno.EIO, "the file took no bytes")
                written += n
            self._fh.flush()
        except (OSError, ValueError) as exc:  # ValueError: the file object was closed under us
            self._cut(payload, written, header_end)
            self._failed(exc, is_row)
            return
        self._good += len(payload)
        self._header_done, self._torn = True, False
        with self._lock:
            self.failing = False
            if is_row and not self._abandoned:
                self.rows_written += 1

    def _cut(self, payload: bytes, written: int, header_end: int) -> None:
        """Remove a partly written line, so the file keeps whole lines only."""
        if not written:
            return
        try:
            self._fh.truncate(self._good)
            self._fh.seek(self._good)
        except Exception:  # a device or pipe cannot be cut: terminate the partial line later
            self._good += written
            self._header_done = self._header_done or written >= header_end
            self._torn = not payload[:written].endswith(b"\n")

    def _count_lost(self) -> None:
        with self._lock:
            if not self._abandoned:  # close() already counted everything the writer held
                self.rows_lost += 1

    def _lost(self, is_row: bool) -> None:
        if is_row:
            self._count_lost()

    def _failed(self, exc: BaseException, is_row: bool) -> None:
        self._retry_at = clock.now() + self._retry_after_s
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        hint = f"; free space in {self.dir}" if getattr(exc, "errno", None) in _DISK_FULL else ""
        text = f"writing the flight log {self.path} failed: {reason}"
        if is_row:
            self._count_lost()
        with self._lock:
            self.error = text
            new_episode, self.failing = not self.failing, True
            lost = self.rows_lost
        if new_episode:
            self._report(f"{text}{hint}; rows are dropped and counted until it can write again ({lost} lost so far)")

    def _check_place(self, t_s: Any = None) -> None:
        check_place(self, t_s)  # rtdpd/io/flightlog_place.py: a removed file or directory

    def _report(self, message: str) -> None:
        if self._on_error is not None:
            with contextlib.suppress(Exception):  # the callback's trouble must not stop the log
                self._on_error(message)

    # ------------------------------------------------------------------ caller's side

    def write(self, row: Mapping[str, Any]) -> None:
        """Queue one row (keys from :data:`COLUMNS`; missing ones are empty). Never blocks,
        never raises: a row that cannot be queued (closed log, stuck writer) is counted lost."""
        overflow = False
        try:
            with self._lock:
                self.rows += 1
            if self._closing:
                raise queue.Full
            self._queue.put_nowait([row.get(c) for c in COLUMNS])
            return
        except queue.Full:
            overflow = not self._closing
        except Exception:  # not a mapping: a caller's bug, still never the flight's problem
            pass
        with self._lock:
            self.rows_lost += 1
            new_episode = overflow and not self.failing
            if new_episode:
                self.failing = True
                self.error = f"the flight-log writer for {self.path} is stuck: {self.MAX_QUEUED_ROWS} rows queued"
        if new_episode:
            self._report(f"{self.error}; rows are dropped and counted until it catches up")

    def close(self, summary: Mapping[str, Any] | None = None, *, timeout_s: float = 10.0) -> bool:
        """Write the remaining rows, fsync and close the CSV, then write ``summary`` (if any)
        with ``log_rows_written``, ``log_rows_lost`` (and ``log_error``) added to a copy.

        Returns whether the summary file was written (False without a summary); why not is in
        ``summary_error``. Never raises; waits at most about ``timeout_s`` for a stuck writer.
        It blocks on the disk: call it off the event loop (``asyncio.to_thread``)."""
        try:
            self._finish(timeout_s)
        except Exception as exc:  # never let the log's end take the daemon's with it
            self.error = f"closing the flight log {self.path} failed: {exc}"
        self.summary_error = None
        if summary is None:
            return False
        self.summary_error = self._write_summary(summary)
        return self.summary_error is None

    def figures(self) -> dict[str, Any]:
        """Rows written and lost, the latest trouble and where the log is: for the journal and
        status, which must say it even when the summary cannot be written."""
        with self._lock:
            out: dict[str, Any] = {"log_rows_written": self.rows_written, "log_rows_lost": self.rows_lost}
            if self.error is not None:
                out["log_error"] = self.error
        out["log_path"] = str(self.path)
        return out

    def _finish(self, timeout_s: float) -> None:
        if self._closing:
            return
        self._closing = True
        deadline = clock.now() + timeout_s
        with contextlib.suppress(queue.Full):
            self._queue.put(_STOP, timeout=timeout_s)
        self._thread.join(max(0.0, deadline - clock.now()))
        if self._thread.is_alive():  # stuck in a write: count what it still holds, leave it be
            with self._lock:
                self._abandoned = True
                self.rows_lost = self.rows - self.rows_written
                self.error = f"the flight-log writer for {self.path} did not finish within {timeout_s:g} s"
            return
        while True:  # a row queued by another thread after the stop: it was never written
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                break
            self._lost(item is not _HEADER and item is not _STOP)
        self._place_retry_at = 0.0
        self._check_place()  # removed after the last row: put back before the summary goes beside it
        if self._gone:  # still gone: what it holds vanishes with the descriptor
            with self._lock:
                self.rows_lost += self.rows_written
                self.rows_written = 0
        with contextlib.suppress(OSError, ValueError, AttributeError):  # a test's file object, a device
            self._fh.flush()
            os.fsync(self._fh.fileno())
        try:
            self._fh.close()
        except (OSError, ValueError) as exc:
            self.error = f"closing the flight log {self.path} failed: {exc}"

    def _write_summary(self, summary: Mapping[str, Any]) -> str | None:
        """Write the summary atomically; None, or why it could not be written."""
        data = dict(summary)
        data["log_rows_written"] = self.rows_written
        data["log_rows_lost"] = self.rows_lost
        if self.error is not None:
            data["log_error"] = self.error
        tmp = self.dir / f".{self.summary_path.name}.tmp"
        try:
            text = json.dumps(data, indent=2, default=str) + "\n"
            with open(tmp, "w", encoding="utf-8") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.summary_path)
        except Exception as exc:
            with contextlib.suppress(OSError):
                tmp.unlink(missing_ok=True)
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            return f"cannot write the flight summary {self.summary_path}: {reason}"
        with contextlib.suppress(OSError):  # make the rename itself durable
            fd = os.open(self.dir, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        return None


_sequence = itertools.count(1)
_sequence_lock = threading.Lock()


def new_log_name(prefix: str = "flight") -> str:
    """``flight-YYYYmmdd-HHMMSS-<pid>-<n>``: UTC time, the process, and a counter so that two
    missions in the same second of one process get different names."""
    with _sequence_lock:
        n = next(_sequence)
    return time.strftime(f"{prefix}-%Y%m%d-%H%M%S", time.gmtime()) + f"-{os.getpid()}-{n}"


# The reader and the removed-file check live in modules of their own (re-exported, used above).
from rtdpd.io.flightlog_place import check_place  # noqa: E402
from rtdpd.io.flightlog_read import MAX_LINE_BYTES as MAX_LINE_BYTES  # noqa: E402
from rtdpd.io.flightlog_read import MAX_LOG_BYTES as MAX_LOG_BYTES  # noqa: E402
from rtdpd.io.flightlog_read import read_flight_log as read_flight_log  # noqa: E402
