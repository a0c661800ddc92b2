"""Which operator command the stepper takes in which stage, and why it refuses the others —
the plan's reading of the table in ``rtdpd.service.admission`` (pure; the stepper hands in a
:class:`CommandView`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from rtdpd.mission.stepper_io import Stage

#: Stages in which the vehicle flies between goals (or climbs to begin): a release drops the payload in flight.
_MOVING = frozenset({Stage.TAKING_OFF, Stage.STARTING, Stage.TRANSPORT, Stage.HANDBACK})


@dataclass(frozen=True)
class CommandView:
    """What the rules need to know of the stepper."""

    stage: Stage
    planned: bool  # a leg's mission exists (the first leg is built)
    retarget: bool  # the current leg's goal may move (the return to A: no)
    next_starting: bool  # the next leg is being built, or built and about to fly
    released_here: bool  # the drop's release happened at this goal
    later_leg: bool  # another transport leg follows the current step
    releasing: bool  # a release is out (the drop's or the operator's)


def refuse_goal(v: CommandView) -> str | None:
    """None if a new goal is flown now (the current leg's), else why not."""
    s = v.stage
    if s in (Stage.READY, Stage.DONE):
        return "no transport in flight"
    if s is Stage.TAKING_OFF or not v.planned:
        return "the vehicle is still taking off: change the goal once the transport has begun"
    if s is Stage.HANDBACK:
        return "the mission is over (handing the vehicle back to PX4); start a new mission for another goal"
    if not v.retarget:
        return "the return leg flies back to A (--return); abort and start a new mission for another goal"
    if s is Stage.PREPARING or v.next_starting:
        return "the return leg to A is starting; start a new mission for another goal"
    if s is Stage.RELEASING or (s is Stage.SETTLING and v.released_here):
        then = "returns to A" if v.later_leg else "hands back"
        return f"the payload was released at B (delivered): the mission {then}; start a new mission for another goal"
    return None


def lambda_target(v: CommandView) -> Literal["this leg", "next leg"] | str:
    """Whose λ a new λ is ("this leg", "next leg"), or why it is refused."""
    s = v.stage
    if s in (Stage.READY, Stage.DONE):
        return "no transport in flight"
    if s is Stage.TAKING_OFF or not v.planned:
        return "the vehicle is still taking off: change λ once the transport has begun"
    if s is Stage.HANDBACK:
        return "the mission is over (handing the vehicle back to PX4): there is no transport left for λ"
    if s in (Stage.STARTING, Stage.TRANSPORT) and not v.next_starting:
        return "this leg"
    if v.later_leg or s is Stage.PREPARING or v.next_starting:
        return "next leg"
    if not v.retarget:
        return "arrived back at A: there is no transport left for λ"
    return "arrived at B (no --return): there is no transport left for λ; it holds B until the hand-back"


def refuse_release(v: CommandView, force: bool) -> str | None:
    """None if the operator's release may go to the gripper now; ``force`` lets it drop the payload in flight."""
    if v.stage is Stage.RELEASING or v.releasing:
        return "the payload is being released right now"
    moving = v.stage in _MOVING or (v.stage is Stage.PREPARING and not v.planned)
    if moving and not force:
        return "the vehicle is flying: a release now drops the payload in flight; add --force"
    return None
