"""File and socket names on the command line that name nothing: refused before any work.

``--plot ""`` (an unset ``$OUT`` in a script) read as "no plot" and the command went on, so a
flight's figure was silently never drawn. Every option the parser marks as naming a file or a
directory (``rtdpd.cli.options.file_arg``: its ``complete`` attribute, which shell completion
reads too) must name one when given.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys

from rtdpd.errors import UsageError


def _chosen(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list[argparse.ArgumentParser]:
    """The parser and the sub-command parsers ``args`` went through (``mission`` then ``start``)."""
    chain = [parser]
    while True:
        sub = next((a for a in chain[-1]._actions if isinstance(a, argparse._SubParsersAction)), None)
        name = getattr(args, sub.dest, None) if sub is not None and sub.dest != argparse.SUPPRESS else None
        if sub is None or name not in sub.choices:
            return chain
        chain.append(sub.choices[name])


def refuse_empty_names(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Raise :class:`UsageError` naming the first file option given an empty (or blank) name."""
    for p in _chosen(parser, args):
        for action in p._actions:
            if getattr(action, "complete", None) is None:
                continue
            value = getattr(args, action.dest, None)
            for name in value if isinstance(value, list) else [value]:
                if isinstance(name, str) and not name.strip():
                    flag = action.option_strings[-1] if action.option_strings else action.metavar or action.dest
                    raise UsageError(f"{flag} needs a file name, got {name!r}")


def print_names_as_typed() -> None:
    """A file name that is not UTF-8 (``$'\\xe4.png'``, read with surrogateescape as Python reads
    every argument) printed as its bytes, as ``ls`` shows it, instead of UnicodeEncodeError in a
    UTF-8 locale, where Python's stdout is strict."""
    out = sys.stdout
    if isinstance(out, io.TextIOWrapper) and out.errors == "strict":
        with contextlib.suppress(ValueError, OSError):  # closed, or not reconfigurable
            out.reconfigure(errors="surrogateescape")
