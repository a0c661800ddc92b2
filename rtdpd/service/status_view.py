"""What ``rtdpd status`` adds to the daemon's own state: what PX4 is doing, the leg and the
place, the plan's ETA, λ per leg, the frames and the flight log — pure functions of plain
values, so every case is unit-tested without a vehicle.

The daemon's state machine says what *the daemon* does; once a mission has ended it is
``idle`` (or ``aborted``, ``handed over``) however the vehicle flies on. :func:`phase` says
what a pilot needs to know instead: ``landing (PX4)`` while PX4 lands the mission's landing,
``PX4 RTL (failsafe or pilot)`` while PX4 flies home on its own, ``hover at A`` at the end of
the return leg. Idle is shown only when PX4 is down (landed, disarmed) or holding.

Frames: every key ending ``_ned_m`` is in PX4's local frame (north, east, down of its EKF
origin, usually home); every key ending ``_ne_m`` is north, east of A (where the mission
started), as goals are given. ``status`` carries both where both are known.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence
from typing import Any

#: ``status["frames"]``: which frame each key suffix means.
FRAMES = {
    "_ned_m": "PX4's local frame: metres north, east, down of its origin (home)",
    "_ne_m": "metres north, east of A, the mission's start (goals are given in it)",
}

#: The daemon's states after a mission (a new one may start).
_AFTER = ("idle", "aborted", "handed over")
#: PX4 modes in which an idle daemon is truly idle: PX4 holds the vehicle where it is.
_HOLDING = ("HOLD", "LOITER")
_NAMES = {"POSCTL": "Position", "ALTCTL": "Altitude", "STABILIZED": "Stabilized", "MANUAL": "Manual"}


def px4_activity(flight_mode: Any, armed: Any, in_air: Any, *, landing_ours: bool = False) -> str | None:
    """What PX4 does with the vehicle while the daemon has no mission; None when nothing is
    to be said (down: landed or disarmed; holding; or not known)."""
    if armed is not True or in_air is not True:
        return None
    mode = flight_mode.removesuffix(" (stale)") if isinstance(flight_mode, str) else ""
    if landing_ours and mode in ("LAND", "OFFBOARD"):  # PX4 acknowledged our Land; its 1 Hz heartbeat may lag
        return "landing (PX4)"
    if not mode or mode.startswith("UNKNOWN") or mode in _HOLDING:
        return None
    if mode == "LAND":
        return "PX4 landing (failsafe or pilot)"
    if mode == "RETURN_TO_LAUNCH":
        return "PX4 RTL (failsafe or pilot)"
    if mode == "TAKEOFF":
        return "PX4 taking off"
    return f"PX4 flying in {_NAMES.get(mode, mode)}"


def phase(state: str, leg: Any, px4: str | None) -> str:
    """The first word of ``rtdpd status``: the daemon's state, with the leg's place named right
    (A on the return leg) and, after a mission, what PX4 is doing if it is not down or holding."""
    if state in _AFTER and px4 is not None:
        return px4
    if leg == "return":
        if state == "hover at B":
            return "hover at A"
        if state in ("transport", "final horizon"):
            return f"{state} (return leg to A)"
    return state


def plan_eta_s(
    policy_mps: Sequence[float], stage_length_m: Sequence[float], stage_time_s: Sequence[float],
    plan_origin_m: float, flown_m: float, distance_m: float, cruise_mps: float | None = None,
    brake_mps2: float | None = None,
) -> float | None:  # fmt: skip
    """Seconds to the goal along the current plan: the planned intervals still ahead (the one
    being flown pro rata), and any distance beyond the plan's horizon at ``cruise_mps`` (the
    planner's steady cruise for λ: a first horizon from rest ends while still accelerating),
    else at the plan's fastest speed, plus the stop at the end (``brake_mps2``: a stop from v
    takes v/(2a) longer than cruising through). None when there is no usable plan."""
    if not stage_length_m or len(stage_time_s) != len(stage_length_m) or not math.isfinite(flown_m):
        return None
    edges = [plan_origin_m]
    for length in stage_length_m:
        edges.append(edges[-1] + float(length))
    here = min(max(flown_m, plan_origin_m), edges[-1])
    k = max(0, bisect.bisect_right(edges, here) - 1)
    eta = 0.0
    for i in range(k, len(stage_length_m)):
        length, t = float(stage_length_m[i]), float(stage_time_s[i])
        if not (math.isfinite(t) and t >= 0.0):
            return None
        ahead = edges[i + 1] - max(here, edges[i])
        eta += t * (ahead / length) if length > 0 else 0.0
    beyond = max(0.0, distance_m - max(edges[-1], flown_m))
    if beyond > 0.0:
        fastest = max((float(v) for v in policy_mps if math.isfinite(float(v))), default=0.0)
        cruise = max(fastest, cruise_mps) if cruise_mps is not None and math.isfinite(cruise_mps) else fastest
        if cruise <= 0.1:
            return None
        eta += beyond / cruise
        if brake_mps2 is not None and brake_mps2 > 0.0:
            eta += cruise / (2.0 * brake_mps2)
    return round(eta, 1)


def mission_eta_s(mission: Any) -> float | None:
    """:func:`plan_eta_s` of a :class:`~rtdpd.mission.TransportMission` as it flies now."""
    plan = getattr(mission, "plan", None)
    distance = getattr(mission, "distance_m", None)
    origin = getattr(mission, "plan_origin_m", None)
    remaining = mission.remaining_m
    if plan is None or not isinstance(distance, (int, float)) or origin is None or not math.isfinite(remaining):
        return None
    flown = max(0.0, float(distance) - remaining)  # on course: the straight line to the goal is the rest
    cruise = None
    planner, env, lam = getattr(mission, "planner", None), getattr(mission, "env", None), getattr(mission, "lam", None)
    if planner is not None and env is not None and isinstance(lam, (int, float)):
        cruise = planner.cruise_speed(env, float(lam))
    settings = getattr(mission, "settings", None)
    brake = getattr(settings, "max_accel_mps2", None)
    return plan_eta_s(list(plan.policy_mps), list(plan.stage_length_m), list(plan.stage_time_s), float(origin),
                      flown, float(distance), cruise, brake if isinstance(brake, (int, float)) else None)  # fmt: skip


def legs_lambda(legs: Sequence[tuple[str, Sequence[float]]]) -> list[dict[str, Any]]:
    """λ as flown per leg: ``[{"leg": "outbound", "lambda": 0.4, "lambdas": [0.7, 0.4]}, ...]``
    (``lambda`` the one flown now, ``lambdas`` every one in order: a change in flight adds one)."""
    return [{"leg": name, "lambda": lams[-1] if lams else None, "lambdas": list(lams)} for name, lams in legs]


def _finite_number(x: Any) -> bool:
    return not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x)


def legs_lambda_text(legs: Any) -> str | None:
    """``λ 0.7 outbound, 0.3 return`` (``0.7→0.4`` where λ changed in flight), for a mission of
    more than one leg or whose λ changed; None otherwise (the plain λ says it all)."""
    if not isinstance(legs, list) or not legs or not all(isinstance(leg, Mapping) for leg in legs):
        return None
    parts, changed = [], False
    for leg in legs:
        lams = leg.get("lambdas")
        if not (isinstance(lams, list) and lams):
            lams = [leg.get("lambda")]
        if not all(_finite_number(v) for v in lams):
            return None
        changed = changed or len(lams) > 1
        parts.append("→".join(f"{v:g}" for v in lams) + f" {leg.get('leg', '?')}")
    return "λ " + ", ".join(parts) if len(legs) > 1 or changed else None


def position_ne_m(position_ned_m: Sequence[float], start_ned: Sequence[float] | None) -> list[float] | None:
    """The vehicle's position north, east of A (the mission's start), or None before one."""
    if start_ned is None:
        return None
    return [round(position_ned_m[0] - start_ned[0], 2), round(position_ned_m[1] - start_ned[1], 2)]


def goal_ned_m(goal_ne_m: Sequence[float], start_ned: Sequence[float] | None) -> list[float] | None:
    """The goal (metres from A) in PX4's local frame, or None before the mission's start is known."""
    if start_ned is None:
        return None
    return [round(start_ned[0] + goal_ne_m[0], 2), round(start_ned[1] + goal_ne_m[1], 2)]


def mission_view(
    mission: Any, *, leg_lambdas: Sequence[tuple[str, Sequence[float]]], position_ned: Sequence[float] | None,
    speed_mps: float | None = None,
) -> dict[str, Any]:  # fmt: skip
    """The status keys of a mission in flight: the plan's ETA (without a plan — braking, the
    last metres onto the goal — the distance over the speed), λ per leg, both frames."""
    eta = mission_eta_s(mission)
    remaining = mission.remaining_m
    if eta is None and speed_mps is not None and speed_mps > 0.3 and math.isfinite(remaining):
        eta = round(remaining / speed_mps, 1)
    out: dict[str, Any] = {"eta_s": eta, "legs": legs_lambda(leg_lambdas)}
    start = mission.start_ned
    out["goal_ned_m"] = goal_ned_m(mission.goal_rel, start)
    if position_ned is not None:
        out["position_ne_m"] = position_ne_m(position_ned, start)
    return out


def headline(status: Mapping[str, Any]) -> str:
    """``rtdpd status``'s first line: the phase and why (the daemon's state beside it when PX4,
    not the daemon, is what the vehicle does now)."""
    state = status.get("state")
    state = state if isinstance(state, str) and state else "—"
    reason = status.get("reason")
    reason = reason if isinstance(reason, str) and reason else "—"
    shown = status.get("phase")
    if not isinstance(shown, str) or not shown or shown == state:
        return f"{state}: {reason}"
    if state in _AFTER:
        return f"{shown} — daemon {state}: {reason}"
    return f"{shown}: {reason}"


def log_line(status: Mapping[str, Any]) -> str | None:
    """``flight log: <path>`` of the mission flying or the last one (its summary beside it, .json)."""
    path = status.get("log_path")
    return f"flight log: {path}" if isinstance(path, str) and path else None


def vehicle_line(status: Mapping[str, Any]) -> str | None:
    """``vehicle: PX4 v1.15.4, MULTICOPTER`` once the daemon has asked."""
    info = status.get("vehicle")
    if not isinstance(info, Mapping):
        return None
    parts = [str(info.get("autopilot") or "autopilot ?"), str(info.get("firmware") or "firmware unknown")]
    if info.get("vehicle"):
        parts.append(str(info["vehicle"]).lower())
    return "vehicle: " + " ".join(parts[:2]) + (f", {parts[2]}" if len(parts) > 2 else "")
