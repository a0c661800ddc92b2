"""``rtdpd status --follow`` on a terminal: each update redraws the last one in place (ANSI
cursor-up and clear-to-end), so the status stays put instead of scrolling. Piped or to a file
every update is printed in full, followed by a blank line, as without a terminal it always was."""

from __future__ import annotations

import math

#: ANSI: to column 1 of the line ``n`` rows up; clear from the cursor to the end of the screen.
_UP = "\x1b[{n}F"
_CLEAR = "\x1b[J"


def rows(text: str, width: int) -> int:
    """Terminal rows ``text`` takes at ``width`` columns (a long line wraps)."""
    width = max(1, width)
    return sum(max(1, math.ceil(len(line) / width)) for line in text.split("\n"))


def frame(text: str, drawn_rows: int, width: int) -> tuple[str, int]:
    """What to write to redraw ``text`` over the ``drawn_rows`` rows the last update took, and
    the rows this one takes (for the next)."""
    back = _UP.format(n=drawn_rows) if drawn_rows > 0 else ""
    return f"{back}{_CLEAR}{text}\n", rows(text, width)
