"""The flight log: rows and unknowns, the summary, crashes, and a disk that fills up."""

from __future__ import annotations

import errno
import json
import math
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from support import until_sync

from rtdpd.errors import FileRefused
from rtdpd.io.flightlog import COLUMNS, FlightLog, FlightLogError, new_log_name, read_flight_log


def settled(log: FlightLog) -> Callable[[], bool]:
    return lambda: log.rows_written + log.rows_lost == log.rows


class FillingDisk:
    """A CSV file on a disk with ``free`` bytes left: writes take what fits, then ENOSPC."""

    def __init__(self, path: Path, free: int) -> None:
        self.fh = open(path, "xb", buffering=0)  # noqa: SIM115 - closed by the log
        self.free = free
        self.partial = False  # a line was written in part

    def write(self, data: bytes) -> int:
        if self.free <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = self.fh.write(data[: self.free]) or 0
        self.free -= n
        self.partial = self.partial or n < len(data)
        return n

    def flush(self) -> None:
        self.fh.flush()

    def truncate(self, size: int) -> int:
        self.free += self.fh.seek(0, os.SEEK_END) - size  # cutting a line frees its bytes
        return self.fh.truncate(size)

    def seek(self, offset: int) -> int:
        return self.fh.seek(offset)

    def fileno(self) -> int:
        return self.fh.fileno()

    def close(self) -> None:
        self.fh.close()


def row(i: int) -> dict[str, Any]:
    return {"t_s": i * 0.1, "phase": "transport", "north_m": float(i), "voltage_v": 16.0}


def test_flight_log_rows_unknowns_and_summary(tmp_path: Path) -> None:
    log = FlightLog(tmp_path, "f1")
    log.write({"t_s": 0.0, "phase": "transport", "current_a": None, "power_w": math.nan, "voltage_v": 16.2})
    log.write({"t_s": 0.1, "event": "replan at boundary 1", "sweep_ms": 0.21})
    assert log.close({"time_s": 1.0, "energy_source": "predicted"}) is True and log.summary_error is None
    cols = read_flight_log(tmp_path / "f1.csv")
    assert cols["current_a"] == [None, None] and cols["power_w"] == [None, None]  # unknown, never a number
    assert cols["voltage_v"][0] == 16.2 and cols["event"][1] == "replan at boundary 1"
    summary = json.loads((tmp_path / "f1.json").read_text())
    assert summary["energy_source"] == "predicted"
    assert (summary["log_rows_written"], summary["log_rows_lost"]) == (2, 0) and "log_error" not in summary
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f1.csv", "f1.json"]  # no temporary left behind
    with pytest.raises(FlightLogError, match="cannot create"):
        FlightLog(tmp_path / "f1.csv", "nested")  # a file where a folder should be


def test_flight_log_survives_a_torn_last_line(tmp_path: Path) -> None:
    path = tmp_path / "crash.csv"
    path.write_text(",".join(COLUMNS) + "\n" + ",".join(["1"] + [""] * (len(COLUMNS) - 1)) + "\n2,trans")
    cols = read_flight_log(path)
    assert cols["t_s"] == [1.0]
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    with pytest.raises(FileRefused, match="not an rtdpd flight log"):
        read_flight_log(tmp_path / "bad.csv")


def test_rows_out_of_time_order_are_refused_naming_the_line(tmp_path: Path) -> None:
    # One writer appends in time order; a log whose time runs back (rows shuffled or spliced) is
    # no flight, and drawing it would cost seconds of zig-zags.
    row = [""] * (len(COLUMNS) - 1)
    path = tmp_path / "shuffled.csv"
    path.write_text(",".join(COLUMNS) + "\n" + "".join(",".join([t, *row]) + "\n" for t in ("1", "2", "2", "1.5", "3")))
    with pytest.raises(FileRefused, match=r"line 5.*t_s 1.5 s is earlier than an earlier row's 2 s"):
        read_flight_log(path)


def test_rows_are_on_disk_before_close(tmp_path: Path) -> None:
    log = FlightLog(tmp_path, "live")
    for i in range(5):
        log.write(row(i))
    until_sync(lambda: log.rows_written == 5, 10.0, "five rows written")
    assert read_flight_log(log.path)["north_m"] == [0.0, 1.0, 2.0, 3.0, 4.0]  # a crash now loses nothing
    log.close()


def test_disk_full_is_reported_once_counted_and_summarised(tmp_path: Path) -> None:
    errors: list[str] = []
    disk: list[FillingDisk] = []
    reported = threading.Event()

    def on_error(message: str) -> None:
        errors.append(message)
        reported.set()

    def opener(path: Path, mode: str, buffering: int = -1) -> FillingDisk:
        disk.append(FillingDisk(path, free=len(",".join(COLUMNS)) + 2 + 100))  # the header and a few rows
        return disk[0]

    log = FlightLog(tmp_path, "full", on_error=on_error, opener=opener, retry_after_s=0.0)
    for i in range(10):
        log.write(row(i))
    assert reported.wait(10.0)
    until_sync(settled(log), 10.0, "all ten rows handled")
    assert errors == [errors[0]] and "No space left on device" in errors[0] and f"free space in {tmp_path}" in errors[0]
    assert log.failing and 0 < log.rows_written < 10 and log.rows_written + log.rows_lost == 10
    kept = log.rows_written
    assert disk[0].partial and log.path.read_bytes().endswith(b"\r\n")  # the part-written line was cut off
    assert read_flight_log(log.path)["north_m"] == [float(i) for i in range(kept)]
    disk[0].free = 10_000  # space freed: the next row is written, the episode ends without a call
    log.write(row(10))
    until_sync(lambda: not log.failing, 10.0, "the log to recover")
    disk[0].free = 0
    log.write(row(11))
    until_sync(lambda: len(errors) == 2, 10.0, "a second episode to be reported")
    assert log.close({"arrived": True}) is True
    assert log.rows == 12 and log.rows_written == kept + 1 and log.rows_lost == 11 - kept
    summary = json.loads(log.summary_path.read_text())
    assert (summary["log_rows_written"], summary["log_rows_lost"]) == (kept + 1, 11 - kept)
    assert "No space left on device" in summary["log_error"]
    assert read_flight_log(log.path)["north_m"][-1] == 10.0


def test_dev_full_loses_every_row_but_never_raises(tmp_path: Path) -> None:
    errors: list[str] = []

    def opener(path: Path, mode: str, buffering: int = -1) -> Any:
        return open("/dev/full", "wb", buffering=0)

    log = FlightLog(tmp_path, "dev-full", on_error=errors.append, opener=opener)
    for i in range(20):
        log.write(row(i))
    until_sync(settled(log), 10.0, "all rows handled")
    assert (log.rows_written, log.rows_lost) == (0, 20) and len(errors) == 1 and log.error is not None
    assert log.close({"arrived": False}) is True
    assert json.loads(log.summary_path.read_text())["log_rows_lost"] == 20


def test_summary_that_cannot_be_written_is_an_answer_not_an_exception(tmp_path: Path) -> None:
    log = FlightLog(tmp_path, "s")
    log.write(row(0))
    log.summary_path.mkdir()  # something in the way of the rename
    assert log.close({"arrived": True}) is False
    assert f"cannot write the flight summary {log.summary_path}" in (log.summary_error or "")
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []
    assert log.close(None) is False and log.summary_error is None  # a second close is harmless too
    log.write(row(1))  # after close: counted lost, not raised
    assert (log.rows, log.rows_written, log.rows_lost) == (2, 1, 1)


def test_odd_rows_and_a_raising_callback_do_not_stop_the_log(tmp_path: Path) -> None:
    def on_error(message: str) -> None:
        raise RuntimeError("the daemon's handler is broken")

    log = FlightLog(tmp_path, "odd", on_error=on_error)
    log.write(42)  # type: ignore[arg-type]  # not a mapping: a caller's bug
    log.write({"t_s": 1.0, "event": object()})
    until_sync(settled(log), 10.0, "both rows handled")
    assert (log.rows_written, log.rows_lost) == (1, 1)
    assert log.close({"x": 1})


def test_a_stuck_writer_drops_rows_and_close_gives_up(tmp_path: Path) -> None:
    unblock = threading.Event()
    errors: list[str] = []

    class HungDisk:
        def write(self, data: bytes) -> int:
            unblock.wait(10.0)
            return len(data)

        def flush(self) -> None: ...

        def close(self) -> None: ...

    class SmallLog(FlightLog):
        MAX_QUEUED_ROWS = 3

    log = SmallLog(tmp_path, "hung", on_error=errors.append, opener=lambda *a, **k: HungDisk())
    for i in range(10):
        log.write(row(i))  # returns at once although nothing can be written
    assert len(errors) == 1 and "is stuck" in errors[0] and log.rows_lost >= 5
    assert log.close({"arrived": True}, timeout_s=0.05) is True
    assert log.rows == log.rows_written + log.rows_lost == 10 and log.rows_written == 0
    assert "did not finish" in json.loads(log.summary_path.read_text())["log_error"]
    unblock.set()
    log._thread.join(10.0)
    assert not log._thread.is_alive()  # the writer ends once it comes back


def test_names_never_collide(tmp_path: Path) -> None:
    names = {new_log_name() for _ in range(1000)}
    assert len(names) == 1000 and all(f"-{os.getpid()}-" in n for n in names)
    first, second = FlightLog(tmp_path, "same"), FlightLog(tmp_path, "same")
    (tmp_path / "orphan.json").write_text("{}")  # a summary whose CSV was deleted keeps its name
    third = FlightLog(tmp_path, "orphan")
    assert (first.name, second.name, third.name) == ("same", "same-1", "orphan-1")
    assert second.path == tmp_path / "same-1.csv" and second.summary_path == tmp_path / "same-1.json"
    for log in (first, second, third):
        log.close()
