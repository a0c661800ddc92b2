"""Which operator command the mission takes in which state, and why it refuses the others.

Every command the control socket accepts must have a consumer in the state it is accepted in:
a goal or λ that nothing will read, or a release nobody accounts for, is a reply that lies.
These rules are pure (the daemon hands in a :class:`MissionView`); the daemon calls them first
in ``set_goal``, ``set_lambda`` and ``gripper_command`` and refuses with the reason returned.
A request's fields (λ in [0, 1], the goal, the flags) were checked before, whatever the state, by
:mod:`rtdpd.service.request_rules`.

=====================  ==========================  ==================================  =====================
state                  goal                        λ                                   gripper release
=====================  ==========================  ==================================  =====================
taking off             refused (not yet planned)   refused (not yet planned)           refused unless forced
starting / transport   flown (outbound leg)        flown                               refused unless forced
hover at B (outbound)  flown: the leg goes on      the return leg's (``--return``)     allowed
releasing payload      refused (delivered)         the return leg's (``--return``)     refused (in progress)
return leg to A        refused (A is the goal)     flown                               refused unless forced
hover at A             refused                     refused                             allowed
handing back           refused                     refused                             refused unless forced
=====================  ==========================  ==================================  =====================

A goal changed while hovering at B is flown (the outbound leg goes on to the new B and a release
asked with ``--release-at-goal`` happens there); with ``--return`` the return leg still goes to A.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rtdpd.service.state import ACTIVE, State

#: States in which the vehicle flies between A and B (or climbs to begin): a release drops the payload in flight.
_MOVING = frozenset({State.TAKEOFF, State.STARTING, State.TRANSPORT, State.FINAL, State.HANDBACK})


@dataclass(frozen=True)
class MissionView:
    """What the rules need to know of the mission (the daemon builds it; see ``Daemon._view``)."""

    state: State
    leg: str | None = None  # "outbound", "return", or None before the transport began
    return_home: bool = False
    goal_pending: bool = False  # a goal change was accepted and is not yet flown
    closed_for: str | None = None  # why goal changes are over (the return leg is starting, the hand-back)
    remaining_m: float = math.nan


def _remaining(v: MissionView) -> str:
    return f", {v.remaining_m:.0f} m to go" if math.isfinite(v.remaining_m) else ""


def refuse_goal(v: MissionView) -> str | None:
    """None if a new goal is flown in this state, else why not."""
    s = v.state
    if s not in ACTIVE:
        return f"no transport in flight ({s.value})"
    if s is State.TAKEOFF:
        return "the vehicle is still taking off: change the goal once the transport has begun"
    if s is State.HANDBACK:
        return "the mission is over (handing the vehicle back to PX4); start a new mission for another goal"
    if v.leg == "return":
        return "the return leg flies back to A (--return); abort and start a new mission for another goal"
    if v.closed_for is not None:
        return f"{v.closed_for}; start a new mission for another goal"
    if s is State.RELEASING:
        then = "returns to A" if v.return_home else "hands back"
        return f"the payload was released at B (delivered): the mission {then}; start a new mission for another goal"
    return None


def refuse_lambda(v: MissionView) -> str | None:
    """None if a new λ is flown (this leg's, or the return leg's still to come), else why not."""
    s = v.state
    if s not in ACTIVE:
        return f"no transport in flight ({s.value})"
    if s is State.TAKEOFF:
        return "the vehicle is still taking off: change λ once the transport has begun"
    if s is State.HANDBACK:
        return "the mission is over (handing the vehicle back to PX4): there is no transport left for λ"
    if s in (State.AT_GOAL, State.RELEASING):
        if v.leg == "return":
            return "arrived back at A: there is no transport left for λ"
        if v.goal_pending and s is State.AT_GOAL:
            return None  # the leg goes on to the new goal with it
        if not v.return_home:
            return "arrived at B (no --return): there is no transport left for λ; it holds B until the hand-back"
    return None  # this leg's worker reads it, or the return leg's planning (then its worker)


def refuse_gripper(v: MissionView, action: str, force: bool) -> str | None:
    """None if ``action`` may go to the gripper now; ``force`` lets a release drop the payload in flight."""
    if action == "status":
        return None
    if v.state is State.RELEASING:
        return "the daemon is releasing the payload at B right now; ask `rtdpd gripper status` after it"
    if action != "release" or v.state not in _MOVING:
        return None
    if force:
        return None
    return (f"the vehicle is flying ({v.state.value}{_remaining(v)}): a release now drops the payload in flight; "
            "add --force to release anyway")  # fmt: skip


def release_in_flight(v: MissionView) -> bool:
    """A release now drops the payload between A and B (not at a goal, not on the ground)."""
    return v.state in _MOVING
