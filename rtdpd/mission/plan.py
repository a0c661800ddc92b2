"""A mission as data: the phases a delivery flies, in order, with nothing executed here.

A plan is a list of steps — take off, transport legs, holds at a drop (release or not, then
settle), hand back (land or hold) — built from what a mission request says. Legs are a list,
not an "outbound" and a "return" field: a route with several drops (issue 19) is a longer list.
:class:`rtdpd.mission.stepper.PlanStepper` flies it; the daemon and the simulator execute the
stepper's requests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Protocol

from rtdpd.errors import InvalidArgument
from rtdpd.mission.settings import check_goal, check_lambda

#: What a leg's model carries: the payload, nothing, or whatever the legs before it left aboard
#: (the return leg after a release at B that may fail).
LegPayload = Literal["carried", "bare", "as left"]
#: A leg's goal in metres north, east of home (A, where the first leg began) or of the leg's start.
GoalFrame = Literal["home", "start"]


@dataclass(frozen=True)
class TakeOff:
    """Arm and take off (PX4 Takeoff) to ``altitude_m`` above the ground; PX4 holds there after."""

    altitude_m: float


@dataclass(frozen=True)
class TransportLeg:
    """One RTDP transport to ``goal_ne_m`` at λ ``lam``; its name is what summaries call it."""

    name: str
    goal_ne_m: tuple[float, float]
    lam: float
    payload: LegPayload = "as left"
    frame: GoalFrame = "home"
    retarget: bool = True  # an operator may move its goal in flight (the return to A: no)


@dataclass(frozen=True)
class Drop:
    """At the leg's goal: hold it (the mission's own hold), release the payload if asked, then
    settle until PX4 can hold the vehicle itself (bounded by the stepper's settle limit)."""

    release: bool = False
    settle: bool = True


@dataclass(frozen=True)
class HandBack:
    """Stop streaming and give PX4 the vehicle: Land there, or Hold."""

    land: bool = False


PlanStep = TakeOff | TransportLeg | Drop | HandBack


class RequestLike(Protocol):
    """What a mission request says (``rtdpd.service.summary.MissionRequest`` is one)."""

    @property
    def lam(self) -> float: ...
    @property
    def goal_ne_m(self) -> tuple[float, float]: ...
    @property
    def altitude_m(self) -> float | None: ...
    @property
    def takeoff(self) -> bool: ...
    @property
    def release_at_goal(self) -> bool: ...
    @property
    def land(self) -> bool: ...
    @property
    def return_home(self) -> bool: ...
    @property
    def lambda_return(self) -> float | None: ...


@dataclass(frozen=True)
class FlightPlan:
    """The steps of one mission, in the order they are flown."""

    steps: tuple[PlanStep, ...]

    def __post_init__(self) -> None:
        if not self.steps or not isinstance(self.steps[-1], HandBack):
            raise InvalidArgument("a flight plan ends with its hand-back (land or hold)")
        if not any(isinstance(s, TransportLeg) for s in self.steps):
            raise InvalidArgument("a flight plan has at least one transport leg")
        for i, s in enumerate(self.steps):
            if isinstance(s, TakeOff) and (i != 0 or not (math.isfinite(s.altitude_m) and s.altitude_m > 0)):
                raise InvalidArgument("take-off is a plan's first step, to a positive altitude")
            if isinstance(s, TransportLeg):
                check_goal(s.goal_ne_m)
                check_lambda(s.lam)

    @property
    def legs(self) -> list[TransportLeg]:
        return [s for s in self.steps if isinstance(s, TransportLeg)]

    @property
    def takeoff(self) -> TakeOff | None:
        first = self.steps[0]
        return first if isinstance(first, TakeOff) else None

    @property
    def handback(self) -> HandBack:
        last = self.steps[-1]
        assert isinstance(last, HandBack)
        return last

    @classmethod
    def delivery(
        cls,
        goal_ne_m: tuple[float, float],
        lam: float,
        *,
        takeoff_altitude_m: float | None = None,
        release_at_goal: bool = False,
        return_home: bool = False,
        lambda_return: float | None = None,
        land: bool = False,
        payload: bool = True,
    ) -> FlightPlan:
        """A→B (with the payload if ``payload``), the drop at B, optionally B→A and a hold at A, the hand-back."""
        if lambda_return is not None and not return_home:
            raise InvalidArgument("lambda_return is the return leg's λ: it needs return")
        steps: list[PlanStep] = []
        if takeoff_altitude_m is not None:
            steps.append(TakeOff(takeoff_altitude_m))
        steps.append(TransportLeg("outbound", goal_ne_m, lam, "carried" if payload else "bare"))
        steps.append(Drop(release=release_at_goal))
        if return_home:
            back = lam if lambda_return is None else lambda_return
            steps.append(TransportLeg("return", (0.0, 0.0), back, "as left", retarget=False))
            steps.append(Drop(release=False))
        steps.append(HandBack(land=land))
        return cls(tuple(steps))

    @classmethod
    def from_request(cls, req: RequestLike, *, default_altitude_m: float, payload: bool = True) -> FlightPlan:
        """The plan a mission request asks for (``default_altitude_m``: the take-off's when it names none)."""
        alt = (req.altitude_m or default_altitude_m) if req.takeoff else None
        return cls.delivery(
            req.goal_ne_m,
            req.lam,
            takeoff_altitude_m=alt,
            release_at_goal=req.release_at_goal,
            return_home=req.return_home,
            lambda_return=req.lambda_return,
            land=req.land,
            payload=payload,
        )
