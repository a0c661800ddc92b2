"""``NAME=VALUE`` parameter assignments for the test vehicle, typed as PX4 types them.

PX4 keeps each parameter as INT32 or FLOAT (REAL32) and its ``param set NAME VALUE`` parses the
text for that type. :func:`parse_assignment` does the same against the test vehicle's own table
(:func:`rtdpd.sim.vehicle.px4.default_params`), so ``COM_OBL_RC_ACT=4`` is stored as the INT32 4
(and read back as 4 by MAVSDK's ``get_param_int``), never as the float 4.0 whose bytes a PX4 would
take for the INT32 1082130432. A name the table does not hold is refused with the close matches;
a value that does not parse for the parameter's type is refused naming the type.
"""

from __future__ import annotations

import difflib
import math
import re
import struct
from collections.abc import Mapping

from rtdpd.errors import InvalidArgument
from rtdpd.sim.vehicle.px4 import PARAM_INT32, Param

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
FLOAT32_MAX = 3.4028234663852886e38
TYPE_NAMES = {PARAM_INT32: "INT32", 9: "FLOAT"}

_INTEGER = re.compile(r"[+-]?\d+")


def shown(text: str, limit: int = 60) -> str:
    """``text`` quoted for a message, cut to ``limit`` characters."""
    return repr(text if len(text) <= limit else text[: limit - 3] + "...")


def type_name(param: Param) -> str:
    """PX4's name of the parameter's type: INT32 or FLOAT."""
    return TYPE_NAMES.get(param.type, str(param.type))


def close_names(name: str, names: list[str], n: int = 3) -> list[str]:
    """Names of ``names`` close to ``name`` (case ignored), the closest first."""
    upper = {k.upper(): k for k in names}
    if name.upper() in upper:  # only the case differs (PX4's names are upper case)
        return [upper[name.upper()]]
    return [upper[m] for m in difflib.get_close_matches(name.upper(), list(upper), n=n, cutoff=0.6)]


def typed_value(param: Param, text: str) -> int | float:
    """``text`` as the value PX4 would store for ``param``: an integer in INT32's range for an
    INT32 parameter, a finite number a float32 holds (rounded to it) for a FLOAT one."""
    value = text.strip()
    if param.type == PARAM_INT32:
        if not _INTEGER.fullmatch(value):
            raise InvalidArgument(
                f"{param.name} is an INT32 parameter: its value must be an integer, got {shown(text)} "
                f"(e.g. {param.name}={int(param.value)})"
            )
        digits = value.lstrip("+-").lstrip("0")
        number = int(value) if len(digits) <= 10 else None  # (int() refuses thousands of digits)
        if number is None or not INT32_MIN <= number <= INT32_MAX:
            raise InvalidArgument(
                f"{param.name} is an INT32 parameter: {shown(value)} is outside [{INT32_MIN}, {INT32_MAX}]"
            )
        return number
    try:
        real = float(value)
    except ValueError as exc:
        raise InvalidArgument(
            f"{param.name} is a FLOAT parameter: its value must be a number, got {shown(text)} "
            f"(e.g. {param.name}={float(param.value):g})"
        ) from exc
    if not math.isfinite(real) or abs(real) > FLOAT32_MAX:
        raise InvalidArgument(
            f"{param.name} is a FLOAT parameter: its value must be a finite float32, got {shown(text)}"
        )
    return float(struct.unpack("<f", struct.pack("<f", real))[0])  # PX4 stores float32


def parse_assignment(text: str, table: Mapping[str, Param]) -> tuple[str, int | float]:
    """``NAME=VALUE`` checked against ``table``: (NAME, the value typed as PX4 stores it)."""
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep or not name or not value.strip():
        raise InvalidArgument(f"expected NAME=VALUE, e.g. COM_OBL_RC_ACT=4; got {shown(text)}")
    param = table.get(name)
    if param is None:
        near = close_names(name, list(table))
        hint = f"did you mean {' or '.join(near)}?" if near else "see `rtdpd sim-vehicle --list-params`"
        raise InvalidArgument(f"the test vehicle has no parameter {shown(name)}; {hint}")
    return name, typed_value(param, value)


def format_value(param: Param) -> str:
    """The value as PX4's ``param show`` prints it: an integer, or the shortest float32 text."""
    if param.type == PARAM_INT32:
        return str(int(param.value))
    value = float(param.value)
    for digits in range(1, 10):
        shortest = float(f"{value:.{digits}g}")
        if struct.pack("<f", shortest) == struct.pack("<f", value):
            return repr(shortest)
    return repr(value)


def param_table_lines(table: Mapping[str, Param]) -> list[str]:
    """One line per parameter: name, type, value; for ``--list-params``."""
    width = max((len(k) for k in table), default=0)
    return [f"{name:<{width}}  {type_name(p):<5}  {format_value(p)}" for name, p in table.items()]


def offboard_loss_note(table: Mapping[str, Param], safe_actions: tuple[int, ...]) -> str | None:
    """What to change when COM_OBL_RC_ACT is one ``rtdpd serve`` refuses (``safe_actions``:
    link.safe_offboard_loss_actions); None when serve accepts it."""
    action = int(table["COM_OBL_RC_ACT"].value)
    if action in safe_actions:
        return None
    fix = min(safe_actions, key=lambda a: a != 4, default=4)
    return (
        f"note: COM_OBL_RC_ACT is {action}, which rtdpd serve refuses (a lost companion would leave the vehicle "
        f"flying); restart with --param COM_OBL_RC_ACT={fix}"
    )


def start_lines(table: Mapping[str, Param], changed: list[str], safe_actions: tuple[int, ...]) -> list[str]:
    """What ``rtdpd sim-vehicle`` says at start about its parameters: those ``changed`` by
    --param, in their type, and :func:`offboard_loss_note`."""
    lines = []
    if changed:
        shown = {name: table[name] for name in changed}  # one entry per name, the last value
        lines.append(
            "parameters set: " + ", ".join(f"{n} = {format_value(p)} ({type_name(p)})" for n, p in shown.items())
        )
    note = offboard_loss_note(table, safe_actions)
    return lines + ([note] if note is not None else [])
