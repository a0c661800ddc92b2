"""Files a user names: read them bounded, write them whole, refuse the rest by name.

One set of guards for every reader and writer of a user's file (config, flight logs, their
summaries, ULogs, plots, airframe overlays):

* only regular files are read: a FIFO (whose ``open`` would wait for a writer), a device
  (``/dev/zero`` never ends), a directory or a socket is refused by ``stat`` before it is
  opened, and again by ``fstat`` on the descriptor (opened ``O_NONBLOCK``) in case the path
  was swapped in between;
* a size cap per kind of file, checked before reading and again while reading (``st_size``
  may lie: ``/proc``, a file still growing), and a cap on the length of one line;
* strict UTF-8: a UTF-16 file or a stray byte is named with its line and offset, and a NUL
  byte marks a binary file;
* an output is checked before any work: its format (from the suffix) among those the writer
  supports, its directory existing, and the path not naming a directory or a device
  (``-o /dev/full``); it is written to a temporary file beside it and renamed, so it is
  either whole or absent, and the real path written is what callers report.

Every refusal is a :class:`FileRefused` (a :class:`~rtdpd.errors.UsageError`: the CLI exits 2
with one line naming the file and what is wrong).
"""

from __future__ import annotations

import contextlib
import os
import stat
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import IO

from rtdpd.errors import FileRefused

__all__ = [
    "PLOT_FORMATS",
    "FileRefused",
    "check_output",
    "decode",
    "kind_of",
    "open_regular",
    "read_bytes",
    "read_lines",
    "write_atomically",
]

#: The figure formats a plot is written in (by its suffix); another is refused before any work.
PLOT_FORMATS = (".png", ".pdf", ".svg")

_READ_FLAGS = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)


def kind_of(mode: int) -> str | None:
    """What a non-regular file is, in words (None for a regular file)."""
    kinds = (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    )
    if stat.S_ISREG(mode):
        return None
    return next((name for test, name in kinds if test(mode)), "not a regular file")


def _size(n: int) -> str:
    return f"{n} bytes" if n < 10 * 1024 * 1024 else f"{n / (1024 * 1024):.0f} MiB"


def _cap(max_bytes: int) -> str:
    if max_bytes % (1024 * 1024) == 0:
        return f"{max_bytes} bytes ({max_bytes // (1024 * 1024)} MiB)"
    return f"{max_bytes} bytes ({max_bytes // 1024} KiB)"


def too_large(path: str | Path, size: str, max_bytes: int, what: str) -> FileRefused:
    return FileRefused(path, "(file)", f"is {size}; {what} may be at most {_cap(max_bytes)}")


def _reason(exc: BaseException) -> str:
    return exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)


def open_regular(path: str | Path, max_bytes: int, what: str = "a file") -> IO[bytes]:
    """A regular file of at most ``max_bytes`` opened for reading (binary, buffered), or
    :class:`FileRefused`. Never blocks: a FIFO or device is refused before it is opened."""
    try:
        kind = kind_of(os.stat(path).st_mode)
        if kind is not None:
            raise FileRefused(path, "(file)", f"is {kind}, not a regular file")
        fd = os.open(path, _READ_FLAGS)
    except FileRefused:
        raise
    except (OSError, ValueError) as exc:  # ValueError: a path with a NUL byte
        raise FileRefused(path, "(file)", f"cannot read: {_reason(exc)}") from exc
    try:
        info = os.fstat(fd)
        kind = kind_of(info.st_mode)
        if kind is not None:
            raise FileRefused(path, "(file)", f"is {kind}, not a regular file")
        if info.st_size > max_bytes:
            raise too_large(path, _size(info.st_size), max_bytes, what)
        return os.fdopen(fd, "rb", buffering=64 * 1024)
    except BaseException:
        os.close(fd)
        raise


def read_bytes(path: str | Path, max_bytes: int, what: str = "a file") -> bytes:
    """The whole of a regular file of at most ``max_bytes``, or :class:`FileRefused`."""
    with open_regular(path, max_bytes, what) as fh:
        try:
            data = fh.read(max_bytes + 1)  # st_size may lie (/proc, a file still growing)
        except OSError as exc:
            raise FileRefused(path, "(file)", f"cannot read: {_reason(exc)}") from exc
    if len(data) > max_bytes:
        raise too_large(path, f"larger than {max_bytes} bytes", max_bytes, what)
    return data


_UTF16 = "is UTF-16 (it starts with a UTF-16 byte-order mark); save it as UTF-8"


def _utf16(data: bytes) -> bool:
    return data.startswith((b"\xff\xfe", b"\xfe\xff"))


def decode(data: bytes, path: str | Path, first_line: int = 1, offset: int = 0) -> str:
    """Strict UTF-8, or :class:`FileRefused` naming the line and byte (a UTF-16 file says so).
    ``first_line``/``offset``: where ``data`` starts in the file (for a file read by lines)."""
    if offset == 0 and _utf16(data):
        raise FileRefused(path, "(file)", _UTF16)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = first_line + data.count(b"\n", 0, exc.start)
        at = offset + exc.start
        problem = f"not UTF-8: byte 0x{data[exc.start]:02x} at byte offset {at}; save it as UTF-8"
        raise FileRefused(path, f"line {line}", problem) from exc


def read_lines(path: str | Path, max_bytes: int, max_line_bytes: int, what: str = "a file") -> Iterator[str]:
    """The lines of a UTF-8 text file (with their line ends), read as they are used: memory
    is bounded by one line. :class:`FileRefused` for a file that is not regular, larger than
    ``max_bytes``, with a line longer than ``max_line_bytes``, binary (a NUL byte) or not UTF-8."""
    fh = open_regular(path, max_bytes, what)
    with fh:
        total = 0
        line_no = 0
        while True:
            try:
                raw = fh.readline(max_line_bytes + 1)
            except OSError as exc:
                raise FileRefused(path, "(file)", f"cannot read: {_reason(exc)}") from exc
            if not raw:
                return
            line_no += 1
            if len(raw) > max_line_bytes:
                raise FileRefused(path, f"line {line_no}", f"is longer than {max_line_bytes} bytes; is this {what}?")
            if line_no == 1 and _utf16(raw):
                raise FileRefused(path, "(file)", _UTF16)
            if b"\x00" in raw:
                problem = f"a NUL byte at byte offset {total + raw.index(0)}: a binary (or UTF-16) file, not {what}"
                raise FileRefused(path, f"line {line_no}", problem)
            text = decode(raw, path, line_no, total)
            total += len(raw)
            if total > max_bytes:
                raise too_large(path, f"larger than {max_bytes} bytes", max_bytes, what)
            yield text


def check_output(path: str | Path, formats: Iterable[str], flag: str) -> Path:
    """The real path an output named ``path`` (the value of ``flag``) will be written to, or
    :class:`FileRefused` before any work: a suffix not among ``formats`` (``".png"``, ...)
    names those supported; a directory, device, FIFO or socket is refused, and so is a
    directory that does not exist or cannot be written."""
    allowed = tuple(f.lower() for f in formats)
    p = Path(path)
    shown = f"{flag} {path}"
    if not str(path) or str(path).endswith(os.sep) or p.name in ("", ".", ".."):
        raise FileRefused(shown, "(file)", "names a directory; give a file name")
    try:
        real = Path(os.path.realpath(p))
        try:
            kind = kind_of(os.stat(real).st_mode)
        except FileNotFoundError:
            kind = None
        if kind is not None:  # a device or directory first: more to the point than its suffix
            raise FileRefused(shown, "(file)", f"is {kind}; give a regular file to write")
        if p.suffix.lower() not in allowed:
            problem = f"format {p.suffix or '(no suffix)'!s} is not supported; use one of {', '.join(allowed)}"
            raise FileRefused(shown, "(file)", problem)
        parent = real.parent
        if not parent.is_dir():
            raise FileRefused(shown, "(file)", f"directory {parent} does not exist")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise FileRefused(shown, "(file)", f"directory {parent} is not writable")
    except (OSError, ValueError) as exc:
        raise FileRefused(shown, "(file)", f"cannot write: {_reason(exc)}") from exc
    return real


def write_atomically(path: str | Path, write: Callable[[IO[bytes]], object]) -> None:
    """Call ``write(fh)`` on a temporary file beside ``path`` (same suffix), fsync it and
    rename it onto ``path``: the file is whole or untouched. An ``OSError`` (disk full, ...)
    is raised after the temporary file is removed."""
    p = Path(path)
    tmp = p.with_name(f".{p.stem}.{os.getpid()}.tmp{p.suffix}")
    try:
        with open(tmp, "xb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise
