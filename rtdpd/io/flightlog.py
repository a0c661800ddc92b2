"""One flight, one CSV file and one JSON summary.

Rows are written by a thread of their own and flushed line by line: the set-point loop only
hands them over, and a crash or SIGKILL loses at most the rows still in flight, never one
already written. Unknown values (current reported as -1 or NaN, say) are written as empty
cells, never as numbers.
"""

from __future__ import annotations

import csv
import json
import math
import os
import queue
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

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
)


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if not math.isfinite(value) else f"{value:.6g}"
    return str(value)


class FlightLog:
    """Append-only CSV of one flight, written and flushed by a background thread."""

    def __init__(self, directory: str | Path, name: str) -> None:
        self.dir = Path(directory)
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            self.path = self.dir / f"{name}.csv"
            self._fh = open(self.path, "x", newline="", encoding="utf-8")  # noqa: SIM115 - lives with the log
        except OSError as exc:
            raise FlightLogError(f"cannot create the flight log in {self.dir}: {exc.strerror or exc}") from None
        self.summary_path = self.dir / f"{name}.json"
        self._writer = csv.writer(self._fh)
        self._writer.writerow(COLUMNS)
        self._fh.flush()
        self._queue: queue.Queue[Sequence[Any] | None] = queue.Queue()
        self._thread = threading.Thread(target=self._drain, name=f"flightlog-{name}", daemon=True)
        self._thread.start()
        self.rows = 0
        self.error: str | None = None

    def _drain(self) -> None:
        while True:
            row = self._queue.get()
            if row is None:
                return
            try:
                self._writer.writerow([_cell(v) for v in row])
                self._fh.flush()
            except OSError as exc:
                self.error = f"writing {self.path} failed: {exc.strerror or exc}"

    def write(self, row: Mapping[str, Any]) -> None:
        """Queue one row (keys from :data:`COLUMNS`; missing ones are empty). Never blocks."""
        self._queue.put_nowait([row.get(c) for c in COLUMNS])
        self.rows += 1

    def close(self, summary: Mapping[str, Any] | None = None) -> None:
        """Write the remaining rows, then the JSON summary (atomically, via a temporary file)."""
        self._queue.put(None)
        self._thread.join(timeout=10.0)
        try:
            self._fh.flush()
            os.fsync(self._fh.fileno())
        except OSError:
            pass
        self._fh.close()
        if summary is not None:
            tmp = self.summary_path.with_suffix(".json.tmp")
            tmp.write_text(json.dumps(dict(summary), indent=2, default=str) + "\n", encoding="utf-8")
            os.replace(tmp, self.summary_path)


def new_log_name(prefix: str = "flight") -> str:
    return time.strftime(f"{prefix}-%Y%m%d-%H%M%S", time.gmtime()) + f"-{os.getpid()}"


def read_flight_log(path: str | Path) -> dict[str, list[Any]]:
    """A flight CSV as columns (floats where numeric, None where empty); a half-written last
    line (a crash) is skipped."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise FlightLogError(f"cannot read {path}: {exc.strerror or exc}") from None
    if not rows or tuple(rows[0][: len(COLUMNS)]) != COLUMNS[: len(rows[0])]:
        raise FlightLogError(f"{path} is not an rtdpd flight log (unexpected header)")
    header = rows[0]
    out: dict[str, list[Any]] = {h: [] for h in header}
    for line_no, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            if line_no == len(rows):
                break  # torn last line
            raise FlightLogError(f"{path}: line {line_no} has {len(row)} fields, expected {len(header)}")
        for h, v in zip(header, row, strict=True):
            if v == "":
                out[h].append(None)
                continue
            try:
                out[h].append(float(v))
            except ValueError:
                out[h].append(v)
    return out
