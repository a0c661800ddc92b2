"""argparse types shared by several commands: each refuses a bad value with a message naming the flag."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

from rtdpd.service.request_rules import lambda_arg


def number(
    flag: str, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False
) -> Callable[[str], float]:
    """An argparse type: a finite number within a range, with an error naming the flag."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"{flag} must be a number, got {text!r}") from exc
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{flag} must be a finite number, got {text!r}")
        below = lo is not None and (value <= lo if lo_open else value < lo)
        above = hi is not None and value > hi
        if below or above:
            left = "(" if lo_open else "["
            raise argparse.ArgumentTypeError(f"{flag} must be within {left}{lo}, {hi}], got {text}")
        return value

    parse.__name__ = flag  # argparse shows the type's name in some messages
    return parse


def integer(flag: str, lo: int, hi: int) -> Callable[[str], int]:
    """An argparse type: an integer within [lo, hi], with an error naming the flag."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"{flag} must be an integer, got {text!r}") from exc
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{flag} must be within [{lo}, {hi}], got {text}")
        return value

    return parse


def pair(flag: str) -> Callable[[str], tuple[float, float]]:
    """An argparse type: two finite numbers NORTH,EAST (or LAT,LON)."""

    def parse(text: str) -> tuple[float, float]:
        parts = text.split(",")
        try:
            a, b = (float(p) for p in parts)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"{flag} must be two numbers NORTH,EAST in metres, got {text!r}") from exc
        if not (math.isfinite(a) and math.isfinite(b)):
            raise argparse.ArgumentTypeError(f"{flag} must be finite, got {text!r}")
        return a, b

    return parse


#: λ's type: a finite number in [0, 1], errors naming --lambda (the request rules' λ, as every
#: way a request arrives has it: rtdpd.service.request_rules)
LAMBDA = lambda_arg("--lambda")


def lambdas(text: str) -> list[float]:
    """``0.2,0.5,0.7``: several λ, each checked as ``--lambda``."""
    return [LAMBDA(part) for part in text.split(",") if part.strip()]
