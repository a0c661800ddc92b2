"""The currency of :class:`rtdpd.mission.stepper.PlanStepper`: what its runner tells it (vehicle
events), what it asks the runner to do (requests), and what one call returns.

The runner (the daemon, the simulator) carries out every request and feeds back the event that
answers it; the stepper reads no clock: every time comes with a sample or an event.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from rtdpd.mission.events import Event
from rtdpd.mission.transport import TransportMission
from rtdpd.mission.types import Setpoint


class Stage(enum.Enum):
    """Where in its plan the stepper is (the leg is :attr:`PlanStepper.leg_index`)."""

    READY = "ready"  # built, not started
    TAKING_OFF = "takeoff"  # ArmAndTakeOff asked; PX4 climbs
    PREPARING = "preparing"  # a leg's tables are being built (BuildLeg asked)
    STARTING = "starting offboard"  # the first leg's first set-point is ready: StartOffboard asked
    TRANSPORT = "transport"  # a leg flies (its TransportMission's phases inside)
    AT_GOAL = "hover at goal"  # arrived at the leg's goal: the drop begins
    RELEASING = "releasing payload"  # Release asked at the drop, or the EPM settling after it
    SETTLING = "settling"  # holding the goal until PX4 could hold it itself
    HANDBACK = "handing back"  # HandBack asked: PX4 lands or holds
    DONE = "done"  # Finish given: nothing more to do


#: Stages in which the stepper's set-points fly the vehicle (PX4 meant to be in OFFBOARD).
STREAMING = frozenset({Stage.STARTING, Stage.TRANSPORT, Stage.AT_GOAL, Stage.RELEASING, Stage.SETTLING})


# ------------------------------------------------------------------ vehicle events (runner → stepper)


@dataclass(frozen=True)
class TakeoffDone:
    """PX4 reached the take-off altitude and holds (Hold after our Takeoff)."""

    t_s: float


@dataclass(frozen=True)
class LegBuilt:
    """The mission a :class:`BuildLeg` asked for, built (its tables too)."""

    t_s: float
    index: int
    mission: TransportMission


@dataclass(frozen=True)
class LegBuildFailed:
    t_s: float
    index: int
    message: str


@dataclass(frozen=True)
class OffboardStarted:
    """PX4 acknowledged the offboard start: the first leg's transport begins."""

    t_s: float


@dataclass(frozen=True)
class Released:
    """The gripper answered a :class:`Release`: ``ok`` with the EPM's settle time, or why not."""

    t_s: float
    ok: bool
    settle_s: float = 0.0
    message: str = ""


@dataclass(frozen=True)
class LeftOffboard:
    """PX4 (a failsafe) or a pilot took the vehicle out of OFFBOARD: the autopilot has the last word."""

    t_s: float
    mode: str


@dataclass(frozen=True)
class HandedBack:
    """PX4 accepted the hand-back (Land or Hold)."""

    t_s: float


@dataclass(frozen=True)
class VehicleFailed:
    """Something the runner could not do (no telemetry, a refused command): the mission ends safe."""

    t_s: float
    message: str


VehicleEvent = (
    TakeoffDone | LegBuilt | LegBuildFailed | OffboardStarted | Released | LeftOffboard | HandedBack | VehicleFailed
)


# ------------------------------------------------------------------ requests (stepper → runner)


@dataclass(frozen=True)
class ArmAndTakeOff:
    altitude_m: float


@dataclass(frozen=True)
class BuildLeg:
    """Run ``build()`` off the event loop (it builds planner tables: seconds), bounded; answer
    :class:`LegBuilt` with its mission or :class:`LegBuildFailed`. Keep stepping meanwhile."""

    index: int
    name: str
    build: Callable[[], TransportMission]


@dataclass(frozen=True)
class StartOffboard:
    """Open the set-point stream with ``setpoint``, start OFFBOARD; answer :class:`OffboardStarted`."""

    setpoint: Setpoint


@dataclass(frozen=True)
class Release:
    """Open the gripper; answer :class:`Released`. ``by`` is "drop" (the plan) or "operator"."""

    by: Literal["drop", "operator"]


@dataclass(frozen=True)
class HandBack:
    """Stop streaming; PX4 Land (``land``) or Hold; answer :class:`HandedBack`."""

    land: bool


@dataclass(frozen=True)
class Hold:
    """End safe: PX4 Hold (only while PX4 is in a mode we put it in; never undo a failsafe)."""

    reason: str


EndKind = Literal["complete", "abort", "handed over"]


@dataclass(frozen=True)
class Finish:
    """The mission is over: write its summary. ``kind``: "complete", "abort", "handed over"."""

    kind: EndKind
    outcome: str


Request = ArmAndTakeOff | BuildLeg | StartOffboard | Release | HandBack | Hold | Finish


# ------------------------------------------------------------------ plan events (for journals and logs)


@dataclass(frozen=True)
class StageChanged:
    t_s: float
    old: Stage
    new: Stage
    leg: str | None
    reason: str


@dataclass(frozen=True)
class LegStarted:
    t_s: float
    index: int
    name: str
    lam: float
    payload: bool
    mass_kg: float


@dataclass(frozen=True)
class LegEnded:
    t_s: float
    index: int
    figures: dict[str, object]  # the summary's leg fields (rtdpd.mission.legs.LegRecord.figures)


PlanEvent = StageChanged | LegStarted | LegEnded


@dataclass
class Output:
    """What one call returns: the set-point to fly now (None: none to send, e.g. taking off),
    whether it came from a trusted sample, requests to carry out in order, and what happened."""

    setpoint: Setpoint | None = None
    requests: list[Request] = field(default_factory=list)
    events: list[Event | PlanEvent] = field(default_factory=list)
    rejected: bool = False  # the sample was refused by the telemetry guard (the set-point is its fallback)


@dataclass(frozen=True)
class Reply:
    """The answer to an operator command: ``ok``, what it did or why it was refused, and the
    requests and events it caused (carry them out as an :meth:`on_sample`'s)."""

    ok: bool
    message: str
    output: Output = field(default_factory=Output)
