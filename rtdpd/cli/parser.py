"""The parser every command is built on: argparse whose errors are one line and exit 2.

A bad flag ends with :class:`UsageError` (one line naming the flag, no usage dump); the
examples of an epilog are printed as written; a value such as ``-200,0`` (a goal south or
west) is a value, not an unknown option.
"""

from __future__ import annotations

import argparse
import re
from typing import Any, NoReturn, TypeAlias

from rtdpd.errors import UsageError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2


class Help(argparse.HelpFormatter):
    """Descriptions wrapped to the terminal; text of several lines (the epilog's examples) as written."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if "\n" in text:
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)


#: A value beginning with '-' that is numbers, comma-separated: -200,0  -1.5,-2  -5e-1  -inf,0
_NUM = r"(?:(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|inf|infinity|nan)"
_NEGATIVE_VALUE = re.compile(rf"-{_NUM}(?:\s*,\s*[-+]?{_NUM})*", re.IGNORECASE)


class Parser(argparse.ArgumentParser):
    """argparse, but its errors are one line (no usage dump) and exit 2, and its examples are
    printed as written."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:  # argparse's own signature, passed on
        kwargs.setdefault("formatter_class", Help)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        # "argument --lambda: --lambda must be ..." -> "--lambda must be ..."
        match = re.match(r"argument (\S+): (.*)", message)
        if match and match.group(2).startswith(match.group(1).split("/")[0]):
            message = match.group(2)
        raise UsageError(message)

    # Any: the private method's return type differs between Python versions (a tuple, or a list of them)
    def _parse_optional(self, arg_string: str) -> Any:
        # "-200,0" and "-1.5,-2" are values (a goal south or west), not options: argparse alone
        # takes only "-200" or "-1.5" for a number, so `--goal -200,0` said "expected one argument".
        if _NEGATIVE_VALUE.fullmatch(arg_string) and not self._has_negative_number_optionals:
            return None
        return super()._parse_optional(arg_string)


#: What each command family's ``add`` receives: the root's sub-commands.
Commands: TypeAlias = "argparse._SubParsersAction[Parser]"
