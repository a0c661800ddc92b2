"""What a transport reports as it flies: its phases and the events of one step.

The daemon, the simulator and the flight plan's stepper all read these; they hold no logic.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from rtdpd.mission.types import Setpoint
from rtdpd.mission.wind import WindRejected
from rtdpd.planner import Environment, PlanResult


class Phase(enum.Enum):
    IDLE = "idle"
    TRANSPORT = "transport"  # horizon sweeps with terminal cost
    FINAL = "final"  # the goal lies within the horizon: finite-stage sweeps
    ARRIVING = "arriving"  # past the last decision: holding B until settled
    ARRIVED = "arrived"
    BRAKING = "braking"  # a sweep failed: braking at the airframe's limits to a stop
    FAILED = "failed"  # stopped, and no plan from rest either: holding where it stopped


@dataclass(frozen=True)
class Replanned:
    t_s: float
    boundary: int  # boundaries passed since the track origin
    s_m: float  # along-track position of that boundary
    start_mps: float
    result: PlanResult


@dataclass(frozen=True)
class BoundariesPassed:
    t_s: float
    first: int
    last: int


@dataclass(frozen=True)
class PhaseChanged:
    t_s: float
    old: Phase
    new: Phase
    reason: str


@dataclass(frozen=True)
class PlanFailed:
    t_s: float
    message: str


@dataclass(frozen=True)
class TelemetryRejected:
    t_s: float
    field: str
    reason: str


@dataclass(frozen=True)
class WindLearned:
    """The learned head wind moved by a step: whoever owns the planner builds ``env``'s tables
    (off the event loop) and hands it back with :meth:`TransportMission.set_environment`."""

    t_s: float
    headwind_mps: float
    step_mps: float
    env: Environment
    source: str = "tilt"  # "tilt" (attitude against the model) or "autopilot" (PX4's WIND_COV)


Event = Replanned | BoundariesPassed | PhaseChanged | PlanFailed | TelemetryRejected | WindLearned | WindRejected


@dataclass(frozen=True)
class StepResult:
    setpoint: Setpoint
    events: list[Event] = field(default_factory=list)
