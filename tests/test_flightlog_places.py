"""A flight log whose directory is removed, made unwritable or full: noticed at the next row
(within a second of flight time at the daemon's ≥ 1 Hz log rate, judged on the rows' own t_s,
not on a clock), put back with the rows so far when it can be, and its rows lost said in the
journal and status even when the summary cannot be written (the daemon's side is
``rtdpd.service.flight_rows.log_closed``, checked here on a stand-in)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from fault_scenarios import FullDisk
from support import until_sync

from rtdpd.io.flightlog import FlightLog, read_flight_log

RATE_HZ = 10.0


def _row(t: float) -> dict[str, Any]:
    return {"t_s": round(t, 3), "phase": "transport", "north_m": t}


def _fly(log: FlightLog, t0: float, t1: float) -> None:
    k = round(t0 * RATE_HZ)
    while k / RATE_HZ < t1 - 1e-9:
        log.write(_row(k / RATE_HZ))
        k += 1
    until_sync(lambda: log.rows_written + log.rows_lost == log.rows, 10.0, "the rows handled")


def test_a_removed_directory_is_noticed_within_a_second_put_back_and_the_rows_restored(tmp_path: Path) -> None:
    flights = tmp_path / "flights"
    errors: list[str] = []
    log = FlightLog(flights, "m1", on_error=errors.append)
    _fly(log, 0.0, 5.0)
    shutil.rmtree(flights)  # mid-flight, at t 5.0 s
    _fly(log, 5.0, 8.0)
    assert len(errors) == 1 and "was removed" in errors[0] and f"made {flights} again" in errors[0]
    assert "copied the 50 rows so far back" in errors[0]
    assert log.removed_at_s is not None and 5.0 <= log.removed_at_s <= 5.0 + 1.0  # flight time, by the rows
    assert log.close({"arrived": True}) is True
    cols = read_flight_log(log.path)
    assert cols["t_s"] == [k / RATE_HZ for k in range(80)]  # mission 1's log: whole
    summary = json.loads(log.summary_path.read_text())
    assert summary["log_rows_written"] == 80 and summary["log_rows_lost"] == 0 and "was removed" in summary["log_error"]


def test_removed_after_the_last_row_is_put_back_before_the_summary(tmp_path: Path) -> None:
    log = FlightLog(tmp_path / "f", "m")
    _fly(log, 0.0, 2.0)
    shutil.rmtree(tmp_path / "f")
    assert log.close({"arrived": True}) is True
    assert len(read_flight_log(log.path)["t_s"]) == 20 and log.summary_path.exists()


def test_a_directory_that_cannot_be_made_again_is_reported_once_and_its_rows_counted_lost(tmp_path: Path) -> None:
    parent = tmp_path / "mnt"
    errors: list[str] = []
    log = FlightLog(parent / "flights", "m", on_error=errors.append, retry_after_s=0.0)
    _fly(log, 0.0, 3.0)
    shutil.rmtree(parent)
    parent.write_text("a file where the directory was")  # the mount point is gone: cannot mkdir
    _fly(log, 3.0, 6.0)
    assert len(errors) == 1 and "cannot be made again" in errors[0] and log.removed_at_s == 3.0
    assert log.close({"arrived": True}) is False  # no directory for the summary either
    assert (log.rows, log.rows_written, log.rows_lost) == (60, 0, 60)
    figures = log.figures()
    assert figures["log_rows_lost"] == 60 and "cannot be made again" in figures["log_error"]
    assert "cannot write the flight summary" in (log.summary_error or "")


def test_the_daemon_says_rows_lost_in_the_journal_and_status_when_the_summary_fails(tmp_path: Path) -> None:
    from rtdpd.service.flight_rows import log_closed

    events: list[tuple[str, str, dict[str, Any]]] = []

    class Stand:  # the few attributes of the daemon log_closed uses
        log_error: str | None = None
        last_summary: dict[str, Any] | None = None

        def log(self, event: str, level: str = "info", **fields: Any) -> None:
            events.append((event, level, fields))

    parent = tmp_path / "mnt"
    log = FlightLog(parent / "flights", "m", retry_after_s=0.0)
    _fly(log, 0.0, 2.0)
    shutil.rmtree(parent)
    parent.write_text("x")
    summary = {"outcome": "arrived"}
    run = type("Run", (), {"summary": summary})()
    stand = Stand()
    stand.last_summary = summary
    ok = log.close(summary)
    log_closed(stand, log, run, ok)  # type: ignore[arg-type]
    (event, level, fields), = events
    assert event == "flightlog.summary_failed" and level == "error"
    assert fields["log_rows_lost"] == 20 and "cannot write the flight summary" in fields["reason"]
    assert stand.last_summary is not None and stand.last_summary["log_rows_lost"] == 20  # status' last_flight
    assert stand.log_error is not None and "cannot write the flight summary" in stand.log_error



def test_a_full_disk_whose_summary_cannot_be_written_still_says_the_rows_lost(tmp_path: Path) -> None:
    from rtdpd.service.flight_rows import log_closed

    events: list[tuple[str, str, dict[str, Any]]] = []
    stand = type("Stand", (), {"log_error": None, "last_summary": None})()
    stand.log = lambda event, level="info", **fields: events.append((event, level, fields))
    errors: list[str] = []
    log = FlightLog(tmp_path, "full", on_error=errors.append, opener=lambda p, m, buffering=0: FullDisk(p, 24_000))
    _fly(log, 0.0, 60.0)
    assert len(errors) == 1 and "No space left on device" in errors[0]
    lost_in_flight = log.rows_lost
    assert lost_in_flight > 0  # what status shows live (Daemon.status: log_rows_lost)
    log.summary_path.mkdir()  # the summary cannot be written either (the disk is full)
    summary = {"outcome": "arrived"}
    run = type("Run", (), {"summary": summary})()
    stand.last_summary = summary
    log_closed(stand, log, run, log.close(summary))  # type: ignore[arg-type]
    (event, level, fields), = events
    assert (event, level) == ("flightlog.summary_failed", "error") and fields["log_rows_lost"] == lost_in_flight
    assert fields["log_rows_written"] + fields["log_rows_lost"] == 600 and "No space" in fields["log_error"]
    assert stand.last_summary["log_rows_lost"] == lost_in_flight
