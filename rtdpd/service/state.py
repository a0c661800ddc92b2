"""The daemon's mission state: one owner, one transition function, every change logged.

Only the event loop's thread may change the state (:meth:`StateMachine.to` checks it):
threads — the watchdog, the mission worker, MAVSDK's callbacks, the log writer — hand their
news to the loop and never write the state themselves. A transition the table below does not
allow is a bug; it is refused and logged at error level rather than flying on confused.

::

    connecting ─► idle ─► takeoff ─► starting offboard ─► transport ⇄ final horizon ─► hover at B
                   ▲                                                                      │  ▲
                   │            ◄──────────── goal changed ───────────────────────────────┘  │
                   └── handing back ◄── releasing payload ◄──────────────────────────────────┘
    hover at B / releasing payload ─► transport (the return leg to A, --return) ─► ... ─► hover at B (A)
    any flying state ─► aborted (the daemon commanded Hold)  |  handed over (PX4 or a pilot took over)
"""

from __future__ import annotations

import enum
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rtdpd import clock


class State(enum.Enum):
    CONNECTING = "connecting"
    IDLE = "idle"
    TAKEOFF = "takeoff"
    STARTING = "starting offboard"
    TRANSPORT = "transport"
    FINAL = "final horizon"
    AT_GOAL = "hover at B"
    RELEASING = "releasing payload"
    HANDBACK = "handing back"
    ABORTED = "aborted"
    HANDED_OVER = "handed over"


#: States in which a mission runs (a new one is refused).
ACTIVE = frozenset({State.TAKEOFF, State.STARTING, State.TRANSPORT, State.FINAL, State.AT_GOAL, State.RELEASING,
                    State.HANDBACK})  # fmt: skip
#: States in which our set-points stream and PX4 is meant to be in OFFBOARD.
STREAMING = frozenset({State.STARTING, State.TRANSPORT, State.FINAL, State.AT_GOAL, State.RELEASING})
#: States whose energy is counted, measured and predicted alike: the transport and the hover at
#: its goal (the EPM's release there included).
COUNTED = frozenset({State.TRANSPORT, State.FINAL, State.AT_GOAL, State.RELEASING})
#: States from which a new mission may start.
READY = frozenset({State.IDLE, State.ABORTED, State.HANDED_OVER})

_ENDS = {State.ABORTED, State.HANDED_OVER}
_ALLOWED: dict[State, set[State]] = {
    State.CONNECTING: {State.IDLE},
    State.IDLE: {State.TAKEOFF, State.STARTING},
    State.TAKEOFF: {State.STARTING} | _ENDS,
    State.STARTING: {State.TRANSPORT} | _ENDS,
    State.TRANSPORT: {State.FINAL, State.AT_GOAL} | _ENDS,
    State.FINAL: {State.TRANSPORT, State.AT_GOAL} | _ENDS,
    State.AT_GOAL: {State.TRANSPORT, State.RELEASING, State.HANDBACK} | _ENDS,
    State.RELEASING: {State.HANDBACK, State.TRANSPORT} | _ENDS,  # transport: the return leg
    State.HANDBACK: {State.IDLE} | _ENDS,
    State.ABORTED: {State.TAKEOFF, State.STARTING},
    State.HANDED_OVER: {State.TAKEOFF, State.STARTING},
}


@dataclass(frozen=True)
class Transition:
    t_s: float  # monotonic
    old: State
    new: State
    reason: str


class StateMachine:
    """The state and its history; ``on_change`` hears of every transition (the flight log)."""

    def __init__(self, log: Callable[..., None], on_change: Callable[[Transition], None] | None = None) -> None:
        self._log = log
        self._on_change = on_change
        self._owner: int | None = None
        self.state = State.CONNECTING
        self.reason = "starting"
        self.history: list[Transition] = []

    def bind_to_this_thread(self) -> None:
        """Called once from the event loop: from then on only this thread may change the state."""
        self._owner = threading.get_ident()

    def to(self, new: State, reason: str, *, level: str | None = None) -> bool:
        """Change the state (logged with ``reason``); False, logged as an error, if not allowed."""
        if self._owner is not None and threading.get_ident() != self._owner:
            self._log("state.wrong_thread", level="error", new=new.value, reason=reason)
            return False
        old = self.state
        if new is old:
            self.reason = reason
            return True
        if new not in _ALLOWED[old]:
            self._log("state.refused", level="error", old=old.value, new=new.value, reason=reason)
            return False
        self.state, self.reason = new, reason
        t = Transition(clock.now(), old, new, reason)
        self.history.append(t)
        del self.history[:-200]
        if level is None:
            level = "warning" if new in _ENDS else "info"
        fields: dict[str, Any] = {"old": old.value, "new": new.value, "reason": reason}
        self._log("mission.state", level=level, **fields)
        if self._on_change is not None:
            self._on_change(t)
        return True

    @property
    def active(self) -> bool:
        return self.state in ACTIVE

    @property
    def streaming(self) -> bool:
        return self.state in STREAMING
