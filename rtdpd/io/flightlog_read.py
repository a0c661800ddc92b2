"""Reading a flight log back (``rtdpd plot``, ``rtdpd calibrate``): the CSV the daemon wrote,
through the shared guards of :mod:`rtdpd.files`, as columns."""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path
from typing import Any

from rtdpd import files
from rtdpd.errors import FileRefused
from rtdpd.io.flightlog import COLUMNS

#: The largest flight log read back (``plot``, ``calibrate``): the daemon's rows are about
#: 150-250 bytes, so 10 Hz for two to three hours; a larger file is refused before it is read.
MAX_LOG_BYTES = 16 * 1024 * 1024
#: The longest line of a flight log read back; a row is a few hundred bytes.
MAX_LINE_BYTES = 16 * 1024
_WHAT = "an rtdpd flight log"


def _header(path: str | Path, first: list[str] | None) -> list[str]:
    if first and first[0].startswith("\ufeff"):  # saved by a spreadsheet: a UTF-8 byte-order mark
        first = [first[0][1:], *first[1:]]
    if not first or tuple(first[: len(COLUMNS)]) != COLUMNS[: len(first)]:
        raise FileRefused(path, "line 1", f"not {_WHAT} (its header is not {COLUMNS[0]},{COLUMNS[1]},...)")
    if len(set(first)) != len(first):
        twice = next(h for h in first if first.count(h) > 1)
        raise FileRefused(path, "line 1", f"column {twice[:40]!r} appears twice in the header")
    return first


def _cell_value(h: str, v: str) -> Any:
    if v == "":
        return None
    if h in _TEXT_COLUMNS:
        return sys.intern(v) if len(v) < 64 else v  # phases and events repeat: one string each
    try:
        return float(v)
    except ValueError:
        return v if len(v) < 64 else v[:64]


def read_flight_log(path: str | Path) -> dict[str, list[Any]]:
    """A flight CSV as columns (floats where numeric, None where empty); a half-written last
    line (a crash) is skipped. Columns an older log lacks are all None (``utc``, ...); the
    ``utc`` column stays text. The file is read as it is parsed, through the shared guards of
    :mod:`rtdpd.files` (regular files only, at most :data:`MAX_LOG_BYTES`, lines of at most
    :data:`MAX_LINE_BYTES`, strict UTF-8, rows in time order): :class:`~rtdpd.errors.FileRefused` names the file
    and the line otherwise, and an unreadable file is a :class:`FlightLogError`."""
    lines = files.read_lines(path, MAX_LOG_BYTES, MAX_LINE_BYTES, _WHAT)
    reader = csv.reader(lines)
    try:
        header = _header(path, next(reader, None))
        out: dict[str, list[Any]] = {h: [] for h in header}
        columns = [out[h] for h in header]
        torn: int | None = None  # a line with the wrong field count: fine only as the last
        times = out.get("t_s")
        last_t = -math.inf
        for row in reader:
            if torn is not None:
                raise FileRefused(path, f"line {torn}", f"has the wrong number of fields, expected {len(header)}")
            if len(row) != len(header):
                torn = reader.line_num
                continue
            for h, col, v in zip(header, columns, row, strict=True):
                col.append(_cell_value(h, v))
            if times is not None and isinstance(t := times[-1], float) and math.isfinite(t):
                if t < last_t:  # one writer appends in time order: rows out of it are no flight
                    raise FileRefused(
                        path, f"line {reader.line_num}", f"t_s {t:g} s is earlier than an earlier row's {last_t:g} s"
                    )
                last_t = t
    except csv.Error as exc:
        raise FileRefused(path, f"line {reader.line_num}", f"not CSV: {exc}") from exc
    n = len(columns[0])
    for c in COLUMNS:
        out.setdefault(c, [None] * n)
    return out


_TEXT_COLUMNS = frozenset({"phase", "event", "utc", "leg"})
