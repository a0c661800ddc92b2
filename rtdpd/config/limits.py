"""How much a config file may make us read, build and quote.

A file is refused before it is parsed when too large, and while it is parsed when nested too
deep, too many values, a value too long or a number written with too many digits; error
messages quote at most :data:`SHOW_CHARS` of a value, so a pilot's terminal never fills with a
megabyte string or a 4000-digit number (whose repr Python may even refuse).
"""

from __future__ import annotations

import math
import reprlib

#: A config file larger than this is refused before it is parsed (the shipped one is 9 KiB).
MAX_FILE_BYTES = 256 * 1024
#: Deepest nesting of mappings and lists (the schema needs 4).
MAX_DEPTH = 32
#: Most YAML values (scalars, lists, mappings) in one file (the shipped one has 254).
MAX_NODES = 10_000
#: Longest scalar in a file and longest string value (a path, a URL, a serial command).
MAX_STRING_CHARS = 4096
#: Most digits a number may be written with; checked before int() or float() sees it.
MAX_NUMBER_DIGITS = 30
#: Values quoted in error messages are cut to this many characters.
SHOW_CHARS = 60

_SHOW = reprlib.Repr()
_SHOW.maxstring = SHOW_CHARS
_SHOW.maxother = SHOW_CHARS
_SHOW.maxlong = SHOW_CHARS
_SHOW.maxlevel = 2
for _attr in ("maxlist", "maxtuple", "maxdict", "maxset", "maxfrozenset", "maxdeque", "maxarray"):
    setattr(_SHOW, _attr, 4)


def show(value: object) -> str:
    """A short, one-line rendering of any value for an error message (at most about
    :data:`SHOW_CHARS` characters, a huge integer by its number of digits)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 128:
        digits = int(value.bit_length() * math.log10(2)) + 1
        return f"{'a negative' if value < 0 else 'an'} integer of about {digits} digits"
    text = " ".join(_SHOW.repr(value).split())
    return text if len(text) <= SHOW_CHARS else text[: SHOW_CHARS - 3] + "..."


def show_key(key: object) -> str:
    """A mapping key as it appears in a dotted path (strings unquoted, everything short)."""
    if isinstance(key, str):
        text = " ".join(key.split()) or repr(key)
        return text if len(text) <= SHOW_CHARS else text[: SHOW_CHARS - 3] + "..."
    return show(key)
