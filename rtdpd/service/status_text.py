"""The daemon's status (:meth:`rtdpd.service.daemon.Daemon.status`) as a pilot reads it.

A pure function of the status dict, so every state it can be in is unit-tested without a
vehicle. Unknown values are "—", never ``None``, ``nan``, ``-0.0`` or a bare list; every
number carries its unit. ``rtdpd status --json`` prints the dict itself, every field.

::

    transport: offboard started
    link connected   armed yes   in air yes   mode OFFBOARD   battery 87 % (15.9 V)
    λ 0.7   to B 123.4 m (goal 250 N 0 E)   speed 7.9 m/s   ETA 16 s   energy 12.3 kJ measured
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from rtdpd.service.px4_limits import limits_line
from rtdpd.service.status_view import headline, legs_lambda_text, log_line, vehicle_line

UNKNOWN = "—"
_SEP = "   "


def number(value: Any, unit: str = "", digits: int = 1) -> str:
    """``value`` rounded to ``digits`` with its unit, or "—" when it is not a finite number."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return UNKNOWN
    rounded = round(float(value), digits) + 0.0  # + 0.0 turns -0.0 into 0.0
    text = f"{rounded:.{digits}f}"
    return f"{text} {unit}" if unit else text


def _lambda(value: Any) -> str:
    return UNKNOWN if number(value) == UNKNOWN else f"{value:g}"


def _yes_no(value: Any) -> str:
    return UNKNOWN if not isinstance(value, bool) else ("yes" if value else "no")


def _text(value: Any) -> str:
    return value if isinstance(value, str) and value else UNKNOWN


def _mode(value: Any) -> str:
    """PX4's flight mode; "(stale)" when no heartbeat said it since the link came back."""
    if not isinstance(value, str) or not value or value.startswith("UNKNOWN"):
        return UNKNOWN
    return value


def link_text(status: Mapping[str, Any]) -> str:
    """Connected, lost for how long, or which URL the daemon is still connecting to."""
    url = _text(status.get("link_url"))
    if status.get("connected") is True:
        return "connected"
    if status.get("autopilot_found") is not True:
        if str(status.get("reason", "")).startswith("connecting to"):
            return f"connecting to {url}"
        return f"not connected ({url})"
    age = status.get("telemetry_age_s")
    if age is None:
        return "autopilot found, no position telemetry yet"
    return f"lost for {number(age, 's')}"


def energy_text(energy_j: Any, source: Any) -> str:
    """Energy in kJ and whether it was measured or is the model's prediction (no current)."""
    if number(energy_j) == UNKNOWN:
        return UNKNOWN
    kind = str(source).split(":", 1)[0] if isinstance(source, str) and source else "source unknown"
    return f"{number(energy_j / 1000.0, 'kJ')} {kind}"


def _goal(value: Any) -> str:
    if isinstance(value, (list, tuple)) and len(value) == 2:
        north, east = number(value[0], digits=0), number(value[1], digits=0)
        if UNKNOWN not in (north, east):
            return f" (goal {north} N {east} E)"
    return ""


def _battery(status: Mapping[str, Any]) -> str:
    pct = number(status.get("battery_pct"), "%", 0)
    volts = number(status.get("battery_v"), "V", 1)
    if volts == UNKNOWN:
        return pct
    return f"{volts}" if pct == UNKNOWN else f"{pct} ({volts})"


def last_flight_text(summary: Mapping[str, Any]) -> str:
    parts = [
        _text(summary.get("outcome")),
        number(summary.get("time_s"), "s"),
        energy_text(summary.get("energy_j"), summary.get("energy_source")),
        legs_lambda_text(summary.get("legs")) or f"λ {_lambda(summary.get('lambda'))}",
        f"{number(summary.get('remaining_m'), 'm', 2)} from {'A' if _returned(summary) else 'B'}",
    ]
    return "last flight: " + _SEP.join(parts)


def _returned(summary: Mapping[str, Any]) -> bool:
    """The flight had a return leg: its end is measured from A, not B."""
    legs = summary.get("legs")
    return isinstance(legs, list) and any(isinstance(g, Mapping) and g.get("leg") == "return" for g in legs)


def battery_check_text(check: Mapping[str, Any]) -> str:
    """The battery check a flying mission was started on, and its verdict since."""
    pred = check.get("predicted")
    total = pred.get("total_wh") if isinstance(pred, Mapping) else None
    line = (
        f"battery check: mission {number(total, 'Wh')} predicted (× {number(check.get('margin'), '', 2)} margin), "
        f"{number(check.get('start_available_wh'), 'Wh')} above the reserve at the start"
    )
    breach = check.get("breach")
    if isinstance(breach, Mapping):
        line += (
            f"; reserve reached ({_text(breach.get('basis'))}): {number(breach.get('needed_wh'), 'Wh')} needed, "
            f"{number(breach.get('available_wh'), 'Wh')} left"
        )
    return line


def wind_text(wind: Mapping[str, Any]) -> str:
    """The head wind flown and where it came from; why PX4's estimate is refused, when it is."""
    text = f"wind {number(wind.get('headwind_mps'), 'm/s')} head ({_text(wind.get('source'))})"
    if wind.get("autopilot_rejected"):
        text += f"{_SEP}{wind['autopilot_rejected']}"
    return text


def format_status(status: Mapping[str, Any]) -> str:
    """A few lines: the phase and why, the link and vehicle, the transport (while one flies) or
    the last flight's summary (when none does), and any device trouble."""
    lines = [headline(status)]
    lines.append(
        _SEP.join(
            (
                f"link {link_text(status)}",
                f"armed {_yes_no(status.get('armed'))}",
                f"in air {_yes_no(status.get('in_air'))}",
                f"mode {_mode(status.get('flight_mode'))}",
                f"battery {_battery(status)}",
            )
        )
    )
    if "lambda" in status:  # a mission is running
        back = status.get("leg") == "return"  # its goal is A (metres from A, as every goal)
        goal = _goal(status.get("goal_ne_m"))
        lines.append(
            _SEP.join(
                (
                    *(("return leg",) if back else ()),
                    legs_lambda_text(status.get("legs")) or f"λ {_lambda(status.get('lambda'))}",
                    f"to {'A' if back else 'B'} {number(status.get('remaining_m'), 'm')}{goal}",
                    f"speed {number(status.get('speed_mps'), 'm/s')}",
                    f"ETA {number(status.get('eta_s'), 's', 0)}",
                    f"energy {energy_text(status.get('energy_j'), status.get('energy_source'))}",
                )
            )
        )
        check = status.get("battery_check")
        if isinstance(check, Mapping):
            lines.append(battery_check_text(check))
        wind = status.get("wind")
        if isinstance(wind, Mapping):
            lines.append(wind_text(wind))
    else:
        last = status.get("last_flight")
        if isinstance(last, Mapping):
            lines.append(last_flight_text(last))
    for extra in (log_line(status), vehicle_line(status), limits_line(status)):
        if extra is not None:
            lines.append(extra)
    for key, what in (("log_error", "flight log"), ("gripper_error", "gripper"), ("power_error", "power")):
        if status.get(key):
            lines.append(f"{what}: {status[key]}")
    return "\n".join(lines)
