"""Fault rows of the files area (issue 16, items 9 and 11): logs that cannot vanish unnoticed,
and hostile files for every reader.

* ``files_log_dir_removed``: the log directory removed mid-flight: a warning in the journal and
  status within a second of flight time (the rows' own t_s), the directory made again with the
  rows so far, the summary beside them, nothing lost; the next mission logs as usual.
* ``files_log_dir_gone``: the directory cannot be made again (its mount point replaced): a
  warning at once; the flight goes on; the rows lost are in the journal and in status although
  no summary can be written.
* ``files_log_disk_24k``: a 24 KB file system: the disk-full warning at once, rows lost live in
  status, and in the journal and status when the summary cannot be written either.
* ``files_hostile_inputs``: the generated hostile files through calibrate/plot/--ulog in-process.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from fault_scenarios import Bench, FaultResult, FullDisk
from support import until

from rtdpd import clock

GOAL = (40.0, 0.0)
_VIRTUAL = {"gripper": {"backend": "virtual"}}


def _flight_time(b: Bench) -> float:
    run = b.daemon.run
    assert run is not None
    return clock.now() - run.accepted_s


async def _rows(b: Bench, n: int) -> None:
    def logged() -> bool:
        run = b.daemon.run
        return run is not None and run.log is not None and run.log.rows_written >= n

    await until(logged, 20.0, f"{n} rows logged")


async def log_dir_removed(tmp: Path) -> FaultResult:
    async with Bench(tmp, overrides=_VIRTUAL) as b:
        await b.start(GOAL, lam=0.5)
        await _rows(b, 20)
        log = b.daemon.run.log  # type: ignore[union-attr]
        assert log is not None
        removed_at = _flight_time(b)
        shutil.rmtree(log.dir)
        await until(lambda: bool(b.log.named("flightlog.write_failed")), 10.0, "the warning")
        status = (await b.request({"cmd": "status"}))["status"]
        latency = (log.removed_at_s or 1e9) - removed_at
        await until(lambda: not b.daemon.sm.active, 60.0, "the mission to end")
        await until(log.summary_path.exists, 10.0, "the summary file")
        summary = json.loads(log.summary_path.read_text())
        rows_in_file = sum(1 for _ in log.path.open()) - 1
        return FaultResult(
            "log directory removed mid-flight",
            "a warning in journal and status within 1 s of flight time; the directory made again with the rows so "
            "far; the summary written; no row lost",
            f"warned {latency:.2f} s after the removal; status log_error {str(status.get('log_error'))[:60]!r}...; "
            f"{rows_in_file} rows in the file, summary says {summary.get('log_rows_written')} written, "
            f"{summary.get('log_rows_lost')} lost",
            "warning latency (s, flight time)",
            round(latency, 3),
            passed=-0.5 <= latency <= 1.0  # a row stamped just before the removal may be the one that notices it
            and "was removed" in str(status.get("log_error"))
            and summary.get("log_rows_lost") == 0
            and rows_in_file == summary.get("log_rows_written")
            and (b.daemon.last_summary or {}).get("arrived") is True,
        )


async def log_dir_gone(tmp: Path) -> FaultResult:
    async with Bench(tmp, overrides=_VIRTUAL) as b:
        await b.start(GOAL, lam=0.5)
        await _rows(b, 20)
        log = b.daemon.run.log  # type: ignore[union-attr]
        assert log is not None
        removed_at = _flight_time(b)
        shutil.rmtree(log.dir)
        log.dir.write_text("a file where the directory was")  # cannot be made again
        await until(lambda: bool(b.log.named("flightlog.write_failed")), 10.0, "the warning")
        status = (await b.request({"cmd": "status"}))["status"]
        latency = (log.removed_at_s or 1e9) - removed_at
        await until(lambda: not b.daemon.sm.active, 60.0, "the mission to end")
        await until(lambda: bool(b.log.named("flightlog.summary_failed")), 20.0, "the summary to fail")
        failed = b.log.named("flightlog.summary_failed")[0]
        last = (await b.request({"cmd": "status"}))["status"].get("last_flight") or {}
        return FaultResult(
            "log directory removed, cannot be made again",
            "a warning within 1 s of flight time; the flight goes on; rows lost in journal and status without "
            "a summary file",
            f"warned {latency:.2f} s after; {(b.daemon.last_summary or {}).get('outcome')}; journal: "
            f"{failed.get('log_rows_lost')} rows lost; status last_flight: {last.get('log_rows_lost')}",
            "rows lost (journal)",
            failed.get("log_rows_lost"),
            passed=-0.5 <= latency <= 1.0  # a row stamped just before the removal may be the one that notices it
            and "cannot be made again" in str(status.get("log_error"))
            and (failed.get("log_rows_lost") or 0) > 0
            and last.get("log_rows_lost") == failed.get("log_rows_lost")
            and (b.daemon.last_summary or {}).get("arrived") is True,
        )


async def log_disk_24k(tmp: Path) -> FaultResult:
    import rtdpd.service.daemon as daemon_module

    real = daemon_module.FlightLog

    def small_disk(directory: Any, name: str, **kw: Any) -> Any:
        return real(directory, name, opener=lambda p, mode, buffering=0: FullDisk(p, 24 * 1024), **kw)

    daemon_module.FlightLog = small_disk  # type: ignore[misc,assignment]
    try:
        async with Bench(tmp, overrides=_VIRTUAL) as b:
            await b.start((60.0, 0.0), lam=0.5)
            await until(lambda: b.daemon.log_error is not None, 60.0, "the disk to fill")
            log = b.daemon.run.log  # type: ignore[union-attr]
            assert log is not None
            log.summary_path.mkdir()  # the summary cannot be written either: the disk is full
            await until(lambda: log.rows_lost > 0, 10.0, "rows lost")
            live = (await b.request({"cmd": "status"}))["status"].get("log_rows_lost")
            await until(lambda: not b.daemon.sm.active, 60.0, "the mission to end")
            await until(lambda: bool(b.log.named("flightlog.summary_failed")), 20.0, "the summary to fail")
            failed = b.log.named("flightlog.summary_failed")[0]
            last = (await b.request({"cmd": "status"}))["status"].get("last_flight") or {}
    finally:
        daemon_module.FlightLog = real  # type: ignore[misc]
    return FaultResult(
        "flight log on a 24 KB file system",
        "the flight goes on; a warning at once; rows lost in status live and in journal and status at the end, "
        "though the summary cannot be written",
        f"{(b.daemon.last_summary or {}).get('outcome')}; status live {live} lost; journal "
        f"{failed.get('log_rows_written')} written / {failed.get('log_rows_lost')} lost; last_flight "
        f"{last.get('log_rows_lost')}",
        "rows lost (journal)",
        failed.get("log_rows_lost"),
        passed=bool(live)
        and (failed.get("log_rows_lost") or 0) >= live
        and last.get("log_rows_lost") == failed.get("log_rows_lost")
        and (b.daemon.last_summary or {}).get("arrived") is True,
    )


async def hostile_inputs(tmp: Path) -> FaultResult:
    from hostile_files import make_cases, problems
    from test_files_fuzz import run_case

    cases = make_cases(tmp / "cases")
    outcomes = [(c, run_case(c)) for c in cases]  # on the main thread: run_case bounds each with SIGALRM
    crashes = sum(o.crash is not None for _, o in outcomes)
    wrong = [c.name for c, o in outcomes if problems(c, o)]
    return FaultResult(
        "hostile files for calibrate, plot, --ulog and outputs",
        "exit 2 with one line naming the file (or a usable result), never a traceback, never a hang",
        f"{len(cases)} runs: {crashes} tracebacks, {len(wrong)} wrong" + (f" (first: {wrong[0]})" if wrong else ""),
        "tracebacks",
        crashes,
        passed=crashes == 0 and not wrong and len(cases) >= 300,
    )


SCENARIOS = {
    "files_log_dir_removed": log_dir_removed,
    "files_log_dir_gone": log_dir_gone,
    "files_log_disk_24k": log_disk_24k,
    "files_hostile_inputs": hostile_inputs,
}

SIMULATED_IN_SUITE = {
    "files_log_dir_gone": "test_flightlog_places.py::"
    "test_a_directory_that_cannot_be_made_again_is_reported_once_and_its_rows_counted_lost",
    "files_log_disk_24k": "test_flightlog_places.py::"
    "test_a_full_disk_whose_summary_cannot_be_written_still_says_the_rows_lost",
    "files_hostile_inputs": "test_files_fuzz.py::test_hostile_files_end_in_one_line_never_a_traceback",
}
