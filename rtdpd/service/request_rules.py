"""The rules a mission request's fields obey, in one place for every way a request arrives.

The control socket, the ground station's MAV_CMD_USER_1..3 and the CLI's flags all build their
requests through these rules, so λ, λ_return, the goal, the altitude and the flags are refused the
same way wherever they come from; only the names in the messages differ (``'lambda'`` on the
socket, ``param1 (lambda)`` at the ground station, ``--lambda`` on the command line: a
:class:`Names`). A :class:`MissionRequest` cannot hold a value these rules refuse.

Which command is taken in which state is :mod:`rtdpd.service.admission`'s; what the daemon can
only judge with the vehicle (its position, mode, battery) stays the daemon's. Light on purpose
(no numpy, no asyncio): the CLI imports it to type its flags.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from rtdpd.errors import RequestError

if TYPE_CHECKING:
    from rtdpd.config import Config

#: How far a goal may be given at all (metres from A, or degrees that convert to it).
MAX_GOAL_M = 100_000.0

#: Converts a WGS-84 goal (lat, lon degrees) to metres north, east of the mission start.
GpsToLocal = Callable[[float, float], tuple[float, float]]


def show(v: object, limit: int = 60) -> str:
    """A value quoted in an error message, cut short: a 4 kB value must not make a 4 kB error."""
    r = repr(v)
    return r if len(r) <= limit else r[: limit - 3] + "..."


def finite(v: object) -> bool:
    """A real number (not a bool, not NaN or infinite)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True)
class Names:
    """How a request's fields are called in its refusals, by whoever sent it.

    ``fields`` maps a field (``lambda``, ``goal[0]``) to its name there; ``flags`` maps a flag to
    how "this flag set" is said there. Unnamed ones are the socket's: ``'lambda'``, ``'return': true``.
    """

    fields: Mapping[str, str] = field(default_factory=dict)
    flags: Mapping[str, str] = field(default_factory=dict)

    def of(self, key: str) -> str:
        return self.fields.get(key, f"'{key}'")

    def flag_on(self, key: str) -> str:
        return self.flags.get(key, f"'{key}': true")


SOCKET = Names()


@dataclass(frozen=True)
class Number:
    """A finite number within [lo, hi]: λ, the altitude."""

    key: str
    lo: float
    hi: float

    def check(self, v: object, names: Names = SOCKET) -> float:
        """``v`` as a float, or :class:`RequestError` naming the field."""
        if not finite(v):
            raise RequestError(f"{names.of(self.key)} must be a finite number, got {show(v)}")
        assert isinstance(v, (int, float))
        if not self.lo <= v <= self.hi:
            raise RequestError(f"{names.of(self.key)} must be within [{self.lo:g}, {self.hi:g}], got {show(v)}")
        return float(v)

    def get(self, req: Mapping[str, object], names: Names = SOCKET, default: float | None = None) -> float:
        """The field from a request (``default`` when it is left out; required when that is None)."""
        if self.key not in req:
            if default is None:
                raise RequestError(f"{names.of(self.key)} is required")
            return default
        return self.check(req[self.key], names)

    def arg_type(self, flag: str) -> Callable[[str], float]:
        """The rule as an argparse ``type`` for ``flag``, in the CLI's words (``--lambda must be ...``)."""

        def parse(text: str) -> float:
            import argparse

            try:
                value = float(text)
            except ValueError:
                raise argparse.ArgumentTypeError(f"{flag} must be a number, got {text!r}") from None
            if not math.isfinite(value):
                raise argparse.ArgumentTypeError(f"{flag} must be a finite number, got {text!r}")
            if not self.lo <= value <= self.hi:
                raise argparse.ArgumentTypeError(f"{flag} must be within [{self.lo!r}, {self.hi!r}], got {text}")
            return value

        parse.__name__ = flag  # argparse shows the type's name in some messages
        return parse


#: The energy/time weight: 1 least energy, 0 least time (the paper's λ).
LAMBDA = Number("lambda", 0.0, 1.0)
#: The return leg's λ (with ``return`` only).
LAMBDA_RETURN = Number("lambda_return", 0.0, 1.0)
#: The take-off altitude above A, metres.
ALTITUDE = Number("alt", 1.0, 500.0)


def lambda_arg(flag: str = "--lambda") -> Callable[[str], float]:
    """The CLI's λ type (``--lambda``, ``--lambda-return``, ``mission lambda L``): :data:`LAMBDA`'s rule."""
    return LAMBDA.arg_type(flag)


def flag(req: Mapping[str, object], key: str, names: Names = SOCKET) -> bool:
    """A true/false field (false when left out)."""
    v = req.get(key, False)
    if not isinstance(v, bool):
        raise RequestError(f"{names.of(key)} must be true or false, got {show(v)}")
    return v


def goal(req: Mapping[str, object], names: Names = SOCKET, gps: GpsToLocal | None = None) -> tuple[float, float]:
    """``goal`` [north_m, east_m], or ``goal_gps`` [lat, lon] through ``gps``, as metres north, east.

    ``gps`` is asked only for a goal that passed every other rule (it reads the vehicle's position).
    """
    if "goal_gps" in req:
        if "goal" in req:
            raise RequestError(f"give {names.of('goal')} or {names.of('goal_gps')}, not both")
        return _gps_goal(req["goal_gps"], names, gps)
    g = req.get("goal")
    if not isinstance(g, list | tuple) or len(g) != 2:
        raise RequestError(f"{names.of('goal')} must be [north_m, east_m], got {show(g)}")
    out = []
    for i, v in enumerate(g):
        if not finite(v) or abs(v) > MAX_GOAL_M:
            raise RequestError(
                f"{names.of(f'goal[{i}]')} must be a finite number of metres (|x| <= 100 km), got {show(v)}"
            )
        out.append(float(v))
    return out[0], out[1]


def _gps_goal(gps_goal: object, names: Names, gps: GpsToLocal | None) -> tuple[float, float]:
    name = names.of("goal_gps")
    if not isinstance(gps_goal, list | tuple) or len(gps_goal) != 2 or not all(finite(v) for v in gps_goal):
        raise RequestError(f"{name} must be [latitude_deg, longitude_deg], got {show(gps_goal)}")
    lat, lon = float(gps_goal[0]), float(gps_goal[1])
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise RequestError(f"{name} is not a position on Earth: {show(gps_goal)}")
    if gps is None:
        raise RequestError(f"{name} cannot be used here: give the goal as north,east metres")
    north, east = gps(lat, lon)
    if math.hypot(north, east) > MAX_GOAL_M:
        raise RequestError(f"{name} is {math.hypot(north, east) / 1000:.0f} km away; at most 100 km")
    return north, east


#: What ``rtdpd gripper`` (the ``gripper`` command's ``action``) may ask of the gripper.
GRIPPER_ACTIONS = ("grab", "release", "status")


def gripper_action(req: Mapping[str, object], names: Names = SOCKET) -> str:
    """The gripper command's ``action``: grab, release or status."""
    action = req.get("action")
    if not isinstance(action, str) or action not in GRIPPER_ACTIONS:
        raise RequestError(f"{names.of('action')} must be grab, release or status, got {show(action)}")
    return action


@dataclass(frozen=True)
class MissionRequest:
    """A mission as asked: every value already passed the rules (building one that breaks them
    raises :class:`RequestError`), so the daemon judges only what needs the vehicle."""

    lam: float
    goal_ne_m: tuple[float, float]
    altitude_m: float | None = None
    takeoff: bool = False
    release_at_goal: bool = False
    land: bool = False
    return_home: bool = False  # fly back to A after B (a second leg, replanned without a released payload)
    lambda_return: float | None = None  # λ of the return leg (None: ``lam``)

    def __post_init__(self) -> None:
        names = Names({"lambda": "lam", "alt": "altitude_m", "goal": "goal_ne_m"}, {"return": "return_home"})
        LAMBDA.check(self.lam, names)
        goal({"goal": list(self.goal_ne_m)}, names)
        if self.altitude_m is not None:
            ALTITUDE.check(self.altitude_m, names)
        if self.lambda_return is not None:
            LAMBDA_RETURN.check(self.lambda_return, names)
            if not self.return_home:
                raise RequestError("lambda_return needs return_home (it is the return leg's λ)")


@dataclass(frozen=True)
class Limits:
    """What a start request is judged against from the configuration (its defaults, its reach)."""

    default_lambda: float
    takeoff_altitude_m: float
    arrival_tolerance_m: float
    max_goal_distance_m: float

    @classmethod
    def from_config(cls, cfg: Config) -> Limits:
        return cls(
            default_lambda=cfg.planner.default_lambda,
            takeoff_altitude_m=cfg.service.takeoff_altitude_m,
            arrival_tolerance_m=cfg.mission.arrival_tolerance_m,
            max_goal_distance_m=cfg.mission.max_goal_distance_m,
        )


def mission_request(
    req: Mapping[str, object], limits: Limits, names: Names = SOCKET, gps: GpsToLocal | None = None
) -> MissionRequest:
    """A start request's fields through the rules: the :class:`MissionRequest`, or the first
    :class:`RequestError` (its message names the field as ``names`` call it)."""
    lam = LAMBDA.get(req, names, limits.default_lambda)
    where = goal(req, names, gps)
    altitude = ALTITUDE.get(req, names, limits.takeoff_altitude_m)
    takeoff, release, land, home = (flag(req, k, names) for k in ("takeoff", "release_at_goal", "land", "return"))
    lam_return = LAMBDA_RETURN.get(req, names) if "lambda_return" in req else None
    if lam_return is not None and not home:
        raise RequestError(f"{names.of('lambda_return')} needs {names.flag_on('return')} (it is the return leg's λ)")
    reach(where, limits, names.of("goal_gps" if "goal_gps" in req else "goal"))
    return MissionRequest(lam, where, altitude, takeoff, release, land, home, lam_return)


def reach(goal_ne_m: tuple[float, float], limits: Limits, name: str = "'goal'") -> None:
    """A goal from A neither where the vehicle is nor beyond ``mission.max_goal_distance_m``."""
    dist = math.hypot(*goal_ne_m)
    if dist < limits.arrival_tolerance_m:
        raise RequestError(
            f"{name}: the goal is where the vehicle already is (within {limits.arrival_tolerance_m:g} m, "
            "mission.arrival_tolerance_m)"
        )
    if dist > limits.max_goal_distance_m:
        raise RequestError(
            f"{name}: the goal is {dist:.0f} m away; at most {limits.max_goal_distance_m:g} m "
            "(mission.max_goal_distance_m)"
        )
