"""The control socket's wire format: one JSON object per line each way, and its limits.

A request line is refused by name, never half-read: longer than :data:`MAX_REQUEST_BYTES`,
nested deeper than :data:`MAX_DEPTH`, a number longer than :data:`MAX_NUMBER_CHARS`, ``NaN`` or
``Infinity``, a key given twice, bytes that are not UTF-8. A reply is ``{"ok": true, ...}`` or
``{"ok": false, "error": "..."}``, one line.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

from rtdpd.errors import RequestError
from rtdpd.service.request_rules import show

MAX_REQUEST_BYTES = 4096
MAX_DEPTH = 16
MAX_NUMBER_CHARS = 20

Reply = dict[str, Any]


class _Constant:
    """``NaN``/``Infinity`` from a request: not a number, so every numeric check refuses it by field."""

    def __init__(self, literal: str) -> None:
        self.literal = literal

    def __repr__(self) -> str:
        return self.literal


def _parse_int(s: str) -> int:
    """json's hook for integers: a 401-digit one would overflow the float checks further on."""
    if len(s.lstrip("-")) > MAX_NUMBER_CHARS:
        raise RequestError(f"number {show(s, 30)} has {len(s.lstrip('-'))} digits; at most {MAX_NUMBER_CHARS}")
    return int(s)


def _parse_float(s: str) -> float:
    """json's hook for other numbers: no precision nobody can fly, and no 1e999 turned into inf."""
    mantissa = re.split("[eE]", s.lstrip("-"), maxsplit=1)[0]
    if len(mantissa.replace(".", "").lstrip("0")) > MAX_NUMBER_CHARS or len(s) > 2 * MAX_NUMBER_CHARS:
        raise RequestError(f"number {show(s, 30)} is too long; at most {MAX_NUMBER_CHARS} significant digits")
    v = float(s)
    if not math.isfinite(v):
        raise RequestError(f"number {show(s, 30)} is out of range")
    return v


def _object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """Refuse a key given twice: which one the daemon would obey is not obvious to whoever sent it."""
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise RequestError(f"field {show(k, 40)} is given twice")
        out[k] = v
    return out


# A string runs to its closing quote or to the end of the line: never a restart, never quadratic.
_STRING = re.compile(r'"(?:[^"\\]|\\.)*"?', re.DOTALL)
_NOT_BRACKET = re.compile(r"[^\[\]{}]+")


def _check_depth(text: str) -> None:
    """Refuse deep nesting before json sees it: its decoder recurses once per level."""
    depth = 0
    for ch in _NOT_BRACKET.sub("", _STRING.sub("", text)):
        depth += 1 if ch in "[{" else -1
        if depth > MAX_DEPTH:
            raise RequestError(f"request is nested deeper than {MAX_DEPTH} levels")


def parse_request(raw: bytes) -> dict[str, Any]:
    """One request line as a dict, or :class:`RequestError` saying what is wrong with it."""
    if len(raw) > MAX_REQUEST_BYTES:
        raise RequestError(f"request longer than {MAX_REQUEST_BYTES} bytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RequestError(f"request is not JSON: not UTF-8 (byte {exc.start})") from exc
    if not text.strip():
        raise RequestError("request is empty: send one JSON object per line")
    _check_depth(text)
    try:
        req = json.loads(
            text, parse_int=_parse_int, parse_float=_parse_float, parse_constant=_Constant, object_pairs_hook=_object
        )
    except json.JSONDecodeError as exc:
        raise RequestError(f"request is not JSON: {exc}") from exc
    if not isinstance(req, dict):
        raise RequestError("request must be a JSON object")
    return req


def _jsonable(o: object) -> object:
    item = getattr(o, "item", None)  # numpy scalars
    return item() if callable(item) else str(o)


def encode_reply(reply: Reply) -> bytes:
    """One reply line (numpy scalars as numbers, anything else unknown as its text)."""
    return (json.dumps(reply, default=_jsonable) + "\n").encode()
